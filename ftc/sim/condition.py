"""The safe condition language of fault triggers, and the trigger keys of a fault.

A fault (``[[fault]]`` at the actuator or ``[[sensor_fault]]``) may carry ``when``,
``until`` and ``repeat`` (their meaning during a run: :mod:`ftc.sim.trigger`). The
condition is parsed with :func:`ast.parse` (``mode="eval"``, which builds a tree and
runs nothing) and the tree is walked against a whitelist: the names of :data:`NAMES`, the
functions of :data:`FUNCTIONS`, numbers, ``+ - * / **``, comparisons, ``and or not``. Any
other node (a call of another name, an attribute, a subscript, a lambda, a string...) is
refused with the offending token; the accepted tree is turned into numpy operations, never
into Python code.
"""

from __future__ import annotations

import ast
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftc import FTCError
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
