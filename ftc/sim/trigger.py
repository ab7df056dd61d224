"""Conditional fault triggers: a safe condition language and its batched evaluation.

A fault (``[[fault]]`` at the actuator or ``[[sensor_fault]]``) may carry

* ``when = "<condition>"``: the fault starts at the first step ``t_k`` (inside its window
  ``[start, end)``) at which the condition holds on the true plant state ``x(t_k)``;
* ``until = "<condition>"``: it ends at the first later step at which that holds;
* ``repeat = "once"`` (default) or ``"every"``: once, the fault acts in its first
  activation only; every, it re-arms after each end and starts again at the next step
  ``when`` holds. Without ``until`` a ``once`` fault stays on to the end of its window
  and an ``every`` fault is on exactly at the steps where ``when`` holds.

A ramp's ``t - start``, a sinusoid's phase and a stuck fault's value at onset are taken
from the activation instant (each activation restarts them).

The condition is parsed with :func:`ast.parse` (``mode="eval"``, which builds a tree and
runs nothing) and the tree is walked against a whitelist: the names of :data:`NAMES`, the
functions of :data:`FUNCTIONS`, numbers, ``+ - * / **``, comparisons, ``and or not``. Any
other node (a call of another name, an attribute, a subscript, a lambda, a string...) is
refused with the offending token; the accepted tree is turned into numpy operations, never
into Python code. Conditions are evaluated for the whole batch at once (one evaluation
per distinct condition text per step, whatever the number of scenarios).
"""

from __future__ import annotations

import ast
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.sim.actuator import ADDITIVE, ActuatorArrays, FaultSpec, fault_wave
from ftc.sim.trajectory import STATE

#: Names a condition may read: the time and the true plant state.
NAMES = ("t", *STATE)
#: Named constants.
CONSTANTS = {"pi": float(np.pi)}
#: Functions a condition may call, with their number of arguments (None: 2 or more).
FUNCTIONS: dict[str, tuple[Callable[..., np.ndarray], int | None]] = {
    "abs": (np.abs, 1), "sin": (np.sin, 1), "cos": (np.cos, 1), "sqrt": (np.sqrt, 1),
    "exp": (np.exp, 1), "min": (np.minimum, None), "max": (np.maximum, None),
}  # fmt: skip
#: Longest condition text accepted [characters].
MAX_LENGTH = 200
REPEAT = ("once", "every")

_BIN = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide,
        ast.Pow: np.power}  # fmt: skip
_CMP = {ast.Lt: np.less, ast.LtE: np.less_equal, ast.Gt: np.greater,
        ast.GtE: np.greater_equal, ast.Eq: np.equal, ast.NotEq: np.not_equal}  # fmt: skip

Env = dict[str, Any]
Fn = Callable[[Env], Any]


def _token(node: ast.AST, text: str) -> str:
    seg = ast.get_source_segment(text, node)
    return seg if seg else type(node).__name__


def _build(node: ast.AST, text: str) -> Fn:
    """The numpy evaluator of one whitelisted node; FTCError naming any other."""
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        c = float(node.value)  # type: ignore[arg-type]
        return lambda env: np.float64(c)
    if isinstance(node, ast.Name):
        if node.id in NAMES:
            name = node.id
            return lambda env: env[name]
        if node.id in CONSTANTS:
            c = CONSTANTS[node.id]
            return lambda env: np.float64(c)
        raise FTCError(f"unknown name {node.id!r} (allowed: {', '.join(NAMES)}, pi)")
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd | ast.Not):
        arg = _build(node.operand, text)
        if isinstance(node.op, ast.Not):
            return lambda env: np.logical_not(arg(env))
        if isinstance(node.op, ast.USub):
            return lambda env: np.negative(arg(env))
        return arg
    if isinstance(node, ast.BinOp) and type(node.op) in _BIN:
        op, lhs, rhs = _BIN[type(node.op)], _build(node.left, text), _build(node.right, text)
        return lambda env: op(lhs(env), rhs(env))
    if isinstance(node, ast.BoolOp):
        parts = [_build(v, text) for v in node.values]
        red = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
        return lambda env: functools.reduce(red, [np.asarray(p(env), dtype=bool) for p in parts])
    if isinstance(node, ast.Compare):
        for o in node.ops:
            if type(o) not in _CMP:
                name = type(o).__name__
                raise FTCError(f"operator {name} in {_token(node, text)!r} is not allowed")
        ops = [_CMP[type(o)] for o in node.ops]
        terms = [_build(node.left, text)] + [_build(c, text) for c in node.comparators]

        def compare(env: Env) -> np.ndarray:
            vals = [f(env) for f in terms]
            out = ops[0](vals[0], vals[1])
            for i in range(1, len(ops)):
                out = out & ops[i](vals[i], vals[i + 1])
            return out

        return compare
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            raise FTCError(
                f"call of {_token(node.func, text)!r} is not allowed "
                f"(functions: {', '.join(FUNCTIONS)})"
            )
        if node.keywords:
            raise FTCError(f"keyword arguments in {_token(node, text)!r} are not allowed")
        fn, arity = FUNCTIONS[node.func.id]
        args = [_build(a, text) for a in node.args]
        if (arity is not None and len(args) != arity) or (arity is None and len(args) < 2):
            raise FTCError(f"{node.func.id}() takes {arity or '2 or more'} arguments")
        if arity is None:
            return lambda env: functools.reduce(fn, [a(env) for a in args])
        return lambda env: fn(*(a(env) for a in args))
    kinds = {ast.Attribute: "attribute access", ast.Subscript: "subscripts",
             ast.Lambda: "lambda", ast.Starred: "starred arguments"}  # fmt: skip
    what = next((v for k, v in kinds.items() if isinstance(node, k)), type(node).__name__)
    raise FTCError(f"{what} not allowed: {_token(node, text)!r}")


@dataclass(frozen=True)
class Condition:
    """A parsed condition: its text and its numpy evaluator (equal texts compare equal)."""

    text: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "_fn", parse_condition(self.text))

    def __call__(self, env: Env) -> np.ndarray:
        with np.errstate(all="ignore"):  # 1/0 is inf, 0/0 NaN (which compares false)
            return np.asarray(self._fn(env), dtype=bool)  # type: ignore[attr-defined]

    def __reduce__(self) -> tuple:
        return (Condition, (self.text,))  # pickled by its text (campaign workers)


def parse_condition(text: str) -> Fn:
    """Parse a condition (see the module docstring); FTCError with the offending token."""
    if not isinstance(text, str):
        raise FTCError(f'{text!r} must be a string, e.g. "abs(theta_l) > 0.1"')
    if len(text) > MAX_LENGTH:
        raise FTCError(f"longer than {MAX_LENGTH} characters")
    if not text.isprintable():
        raise FTCError(f"{text!r} holds a non-printable character")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise FTCError(f"{text!r} is not a condition ({exc.msg})") from None
    except (RecursionError, MemoryError, ValueError):
        raise FTCError(f"{text!r} is nested too deeply") from None
    body = tree.body
    logical = isinstance(body, ast.Compare | ast.BoolOp) or (
        isinstance(body, ast.UnaryOp) and isinstance(body.op, ast.Not)
    )
    fn = _build(body, text.strip())
    if not logical:
        raise FTCError(f'{text!r} is not a comparison (e.g. "abs(theta_l) > 0.1")')
    return fn


@dataclass(frozen=True)
class Trigger:
    """The ``when`` / ``until`` / ``repeat`` keys of one fault."""

    when: Condition
    until: Condition | None = None
    repeat: str = "once"


TRIGGER_KEYS = ("when", "until", "repeat")


def parse_trigger(raw: dict, where: str) -> Trigger | None:
    """The trigger of a fault table (None without ``when``), naming the key at fault."""
    if "when" not in raw:
        for key in ("until", "repeat"):
            if key in raw:
                raise FTCError(f"{where}.{key} needs a 'when' condition")
        return None
    conds = {}
    for key in ("when", "until"):
        if key in raw:
            try:
                conds[key] = Condition(raw[key])
            except FTCError as exc:
                raise FTCError(f"{where}.{key}: {exc}") from None
    repeat = raw.get("repeat", "once")
    if repeat not in REPEAT:
        raise FTCError(f"{where}.repeat={repeat!r}: expected one of {', '.join(REPEAT)}")
    return Trigger(conds["when"], conds.get("until"), repeat)


class TriggerBank:
    """The activation state of F triggered faults of a batch, advanced once per step.

    Parameters
    ----------
    rows
        (F,) the batch row of each fault.
    triggers
        (F,) their triggers.
    windows
        (F, 2) their windows ``[start, end)`` [s].
    """

    def __init__(self, rows: np.ndarray, triggers: list[Trigger], windows: np.ndarray) -> None:
        self.rows = np.asarray(rows, dtype=int)
        self.start, self.end = windows[:, 0], windows[:, 1]
        F = self.rows.shape[0]
        conds: dict[str, Condition] = {}
        for tr in triggers:
            for c in (tr.when, tr.until):
                if c is not None:
                    conds.setdefault(c.text, c)
        self.conds = list(conds.values())
        index = {c.text: i for i, c in enumerate(self.conds)}
        self.when = np.array([index[tr.when.text] for tr in triggers], dtype=int)
        self.until = np.array(
            [-1 if tr.until is None else index[tr.until.text] for tr in triggers], dtype=int
        )
        self.every = np.array([tr.repeat == "every" for tr in triggers], dtype=bool)
        self.active = np.zeros(F, dtype=bool)
        self.done = np.zeros(F, dtype=bool)
        self.t_on = np.full(F, np.nan)
        #: (F,) the first activation time of each fault (NaN: never started).
        self.first_on = np.full(F, np.nan)
        self.started = self.stopped = np.zeros(F, dtype=bool)

    def update(self, t: float, x: np.ndarray) -> np.ndarray:
        """Advance to step ``t`` on the true states ``x`` (B, 4); the (F,) active mask."""
        env = {"t": np.float64(t), **{s: x[:, i] for i, s in enumerate(STATE)}}
        held = np.stack([np.broadcast_to(c(env), x.shape[:1]) for c in self.conds])  # (C, B)
        when = held[self.when, self.rows]
        until = np.where(self.until >= 0, held[np.maximum(self.until, 0), self.rows], False)
        inside = (t >= self.start) & (t < self.end)
        level = self.every & (self.until < 0)  # on exactly while `when` holds
        stop = self.active & ((self.until >= 0) & until | level & ~when)
        self.done |= stop & ~self.every
        start = ~self.active & ~self.done & when
        was = self.active
        self.active = (self.active & ~stop | start) & inside
        #: (F,) the faults that started / ended at this step.
        self.started, self.stopped = self.active & ~was, was & ~self.active
        self.t_on = np.where(start & inside, t, self.t_on)
        self.first_on = np.where(np.isnan(self.first_on) & self.active, t, self.first_on)
        return self.active


class ActuatorTriggers:
    """The triggered actuator faults (``[[fault]]`` with ``when``) of a batch.

    Their effect is added to the precomputed actuator arrays of the current signal window
    in place, step by step (:meth:`apply`), combining with the untriggered faults as
    :func:`ftc.sim.actuator.fault_arrays` combines faults: losses multiply the gain,
    additive faults add, a stuck fault overrides.
    """

    def __init__(self, faults: list[list[FaultSpec]]) -> None:
        pairs = [(b, f) for b, fs in enumerate(faults) for f in fs if f.trigger is not None]
        self.rows = np.array([b for b, _ in pairs], dtype=int)
        self.specs = [f for _, f in pairs]
        windows = np.array([[f.start, f.end] for f in self.specs]).reshape(-1, 2)
        self.bank = TriggerBank(self.rows, [f.trigger for f in self.specs], windows)  # type: ignore[misc]
        self.groups = group_kinds(self.specs)

    def apply(self, act: ActuatorArrays, j: int, t: float, x: np.ndarray) -> np.ndarray:
        """Add the triggered faults active at ``t`` to column ``j`` of ``act``; the (F,)
        active mask."""
        on = self.bank.update(t, x)
        tau = t - self.bank.t_on
        for kind, idx, get in self.groups:
            live = idx[on[idx]]
            if live.size == 0:
                continue
            rows = self.rows[live]
            if kind in ADDITIVE:
                sub = live_get(get, on[idx])
                wave = np.broadcast_to(fault_wave(kind, sub, np.full(live.size, t), tau[live]),
                                       live.shape)  # fmt: skip
                np.add.at(act.add[:, j], rows, wave)
            elif kind == "loss":
                np.multiply.at(act.gain[:, j], rows, 1.0 - live_get(get, on[idx])("rho", 0.0))
            elif kind == "stuck":
                act.stuck[rows, j] = True
                act.stuck_value[rows, j] = live_get(get, on[idx])("value", np.nan)
        return on


Getter = Callable[[str, float], np.ndarray]


def group_kinds(specs: list) -> list[tuple[str, np.ndarray, Getter]]:
    """Faults grouped by kind: (kind, their indices (G,), ``get(key, default)`` giving
    a (G,) array of that value), so that each kind is evaluated once per step for all its
    faults (no loop over scenarios)."""
    out: list[tuple[str, np.ndarray, Getter]] = []
    for kind in dict.fromkeys(s.type for s in specs):
        idx = np.array([i for i, s in enumerate(specs) if s.type == kind], dtype=int)
        members = [specs[i] for i in idx]

        def get(key: str, default: float, members: list = members) -> np.ndarray:
            return np.array([float(m.values.get(key, default)) for m in members])

        out.append((kind, idx, functools.cache(get)))
    return out


def live_get(get: Getter, mask: np.ndarray) -> Getter:
    """``get`` restricted to the faults of ``mask``."""
    return lambda key, default: get(key, default)[mask]
