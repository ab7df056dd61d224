"""The "true" plant: the MJCF flexible joint robot, with parameters swapped through MjSpec.

State mapping (documented in ``docs/model.md``)::

    x = [theta_m, omega_m, theta_l, omega_l] = [qpos[0], qvel[0], qpos[1], qvel[1]]

The MuJoCo full-physics state used by ``rollout`` is ``[time, qpos0, qpos1, qvel0, qvel1]``.
``ctrl`` is the motor voltage; ``qfrc_applied`` carries generalised torques used to realise
the velocity rows of the disturbance R d (see :mod:`ftc.model.disturbance`).
"""

from __future__ import annotations

import collections
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from ftc import FTCError, InternalError
from ftc.model.params import Params
from ftc.resources import default_mjcf

DEFAULT_MJCF = default_mjcf()

#: Index of x's components in MuJoCo's full-physics state [time, qpos0, qpos1, qvel0, qvel1].
X_FROM_FULLPHYSICS = np.array([1, 3, 2, 4])
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED

INTEGRATORS = {
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


@dataclass(frozen=True)
class PlantSettings:
    """Numerical settings of the MuJoCo plant: integrator and time step [s]."""

    integrator: str = "RK4"
    timestep: float = 1e-3

    def __post_init__(self) -> None:
        if self.integrator not in INTEGRATORS:
            raise FTCError(
                f"integrator={self.integrator!r}: expected one of {', '.join(INTEGRATORS)}"
            )
        ts = self.timestep
        if isinstance(ts, bool) or not isinstance(ts, int | float):
            raise FTCError(f"timestep={ts!r} must be a positive number")
        if not (np.isfinite(ts) and ts > 0):
            raise FTCError(f"timestep={ts!r} must be a positive number")


def _one_line(exc: BaseException) -> str:
    """MuJoCo's (often multi-line) error message squeezed onto one line."""
    return " ".join(str(exc).split()) or type(exc).__name__


def load_spec(path: str | Path | None = None) -> mujoco.MjSpec:
    """Parse the MJCF file into an :class:`mujoco.MjSpec` (clear error if missing/invalid)."""
    p = Path(path) if path is not None else DEFAULT_MJCF
    if not p.is_file():
        raise FTCError(f"MJCF file not found: {p}")
    try:
        return mujoco.MjSpec.from_file(str(p))
    except ValueError as exc:
        raise FTCError(f"invalid MJCF {p}: {_one_line(exc)}") from None


def apply_params(
    spec: mujoco.MjSpec, params: Params, settings: PlantSettings = PlantSettings()
) -> mujoco.MjSpec:
    """Write physical parameters and numerical settings into ``spec`` (in place).

    The link's inertial carries ``Jl - m h^2`` about its centre of mass, because MuJoCo
    adds ``m h^2`` (parallel axis) to obtain the inertia ``Jl`` about the joint axis.
    """
    try:
        rotor_joint = spec.joint("theta_m")
        link_joint = spec.joint("theta_l")
        spring = spec.tendon("spring")
        motor = spec.actuator("motor")
        link = spec.body("link")
        rotor = spec.body("rotor")
    except (KeyError, ValueError) as exc:
        raise FTCError(f"MJCF model lacks a required named element: {exc}") from None
    named = (("theta_m", rotor_joint), ("theta_l", link_joint), ("spring", spring))
    for name, el in (*named, ("motor", motor)):
        if el is None:
            raise FTCError(f"MJCF model lacks the element named {name!r}")
    if link is None or rotor is None:
        raise FTCError("MJCF model lacks the bodies named 'rotor' and 'link'")

    damping = np.zeros_like(np.asarray(rotor_joint.damping, dtype=float))
    damping[0] = params.Bv
    rotor_joint.damping = damping
    stiffness = np.zeros_like(np.asarray(spring.stiffness, dtype=float))
    stiffness[0] = params.k
    spring.stiffness = stiffness
    spring.springlength = np.zeros_like(np.asarray(spring.springlength, dtype=float))
    gear = np.zeros(6)
    gear[0] = params.Ktau
    motor.gear = gear
    motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE

    rotor.explicitinertial = True
    rotor.inertia = np.full(3, params.Jm)
    link.explicitinertial = True
    link.mass = params.m
    link.ipos = np.array([0.0, 0.0, -params.h])
    link.inertia = np.full(3, params.Jl - params.m * params.h**2)

    spec.option.gravity = np.array([0.0, 0.0, -params.g])
    spec.option.timestep = settings.timestep
    spec.option.integrator = INTEGRATORS[settings.integrator]
    return spec


#: MuJoCo's latest warning messages, newest last (see :func:`capture_mujoco_warnings`).
MUJOCO_WARNINGS: collections.deque[str] = collections.deque(maxlen=32)


def _keep_warning(message: str) -> None:
    MUJOCO_WARNINGS.append(" ".join(str(message).split()))


def capture_mujoco_warnings() -> None:
    """Route MuJoCo's warnings to :data:`MUJOCO_WARNINGS` (idempotent, process-wide).

    MuJoCo's default handler prints a warning on stdout and appends it to a
    ``MUJOCO_LOG.TXT`` in the working directory, i.e. into the user's directory.
    Warnings matter here as signals, not text: an unstable simulation (``Nan, Inf or
    huge value in QACC``) is reset by MuJoCo, which the engine reads from the warning
    counters (``data.warning``) and reports as a divergence. Called by
    :func:`load_model` and :class:`BatchPlant`, so any plant ftc builds is covered.
    """
    if mujoco.get_mju_user_warning() is not _keep_warning:
        mujoco.set_mju_user_warning(_keep_warning)


def load_model(
    params: Params | None = None,
    settings: PlantSettings = PlantSettings(),
    mjcf: str | Path | None = None,
) -> mujoco.MjModel:
    """Compile the MJCF model with ``params`` swapped in through MjSpec."""
    capture_mujoco_warnings()
    spec = apply_params(load_spec(mjcf), params or Params(), settings)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise FTCError(f"MuJoCo refused the model: {_one_line(exc)}") from None
    if (model.nq, model.nv, model.nu) != (2, 2, 1):
        raise FTCError(
            f"MJCF model has nq={model.nq}, nv={model.nv}, nu={model.nu}; the flexible "
            "joint needs exactly two hinges (theta_m, theta_l) and one actuator"
        )
    return model


def get_x(data: mujoco.MjData) -> np.ndarray:
    """x = [theta_m, omega_m, theta_l, omega_l] from MuJoCo data."""
    return np.array([data.qpos[0], data.qvel[0], data.qpos[1], data.qvel[1]])


def set_x(data: mujoco.MjData, x: np.ndarray) -> None:
    """Write x = [theta_m, omega_m, theta_l, omega_l] into MuJoCo data."""
    data.qpos[:] = (x[0], x[2])
    data.qvel[:] = (x[1], x[3])


def fullphysics_from_x(x: np.ndarray, t: np.ndarray | float = 0.0) -> np.ndarray:
    """Batch of full-physics states (B, 5) from states (B, 4) and times."""
    x = np.atleast_2d(x)
    s = np.empty((x.shape[0], 5))
    s[:, 0] = t
    s[:, X_FROM_FULLPHYSICS] = x
    return s


def warnings_raised(data: mujoco.MjData) -> dict[str, int]:
    """MuJoCo warnings that fired on ``data`` (name -> count), empty when clean."""
    out = {}
    for name, w in mujoco.mjtWarning.__members__.items():
        if name == "mjNWARNING":
            continue
        n = data.warning[int(w)].number
        if n:
            out[name] = int(n)
    return out


class BatchPlant:
    """A batch of MuJoCo plants (one model per scenario, possibly different) stepped together:
    the one way ftc steps the plant.

    Each :meth:`step` advances every scenario by one time step with its own control voltage
    and applied generalised forces, with no Python loop over scenarios. Two methods:

    ``"batch"`` (the default when ``mujoco.batch`` is there)
        ``mujoco.batch.Batch`` on ONE model: the scenarios' models differ only in their
        parameters, so the batch runs on the first model with those fields made
        per-simulation (``Batch.expand``, then ``set_const`` for the derived constants),
        and one model stays in the cache from step to step instead of B. Every expandable
        model field is checked equal to the scenario's own compiled model, so each scenario
        steps on exactly its own numbers, bit-identical to the rollout
        (``tests/test_campaign.py``); when a check fails the Batch runs on the models
        themselves (``set_models``). :attr:`mode` says which (``"expanded"``, ``"models"``).
    ``"rollout"``
        ``mujoco.rollout`` over the B models (``nthread`` threads); :attr:`mode` is
        ``"rollout"``. Also the fallback when a Batch cannot be built.

    MuJoCo resets a simulation it finds unstable (a NaN, inf or huge qacc, qpos or qvel)
    and carries on from the reset state, so the states alone can look fine. After each step
    :attr:`unstable` is None when no simulation raised a MuJoCo warning, else a (B,) mask of
    those that did, with the warning's text per simulation in :attr:`causes`. In a Batch
    each simulation has its own counters (``Batch.warning``, cleared here once read);
    ``rollout`` clears a data's counters for each scenario, so there the time stamp tells:
    a reset sets ``time`` to 0 before the step, so the step ends at ``dt`` instead of
    ``t + dt`` (bit-exact otherwise, checked for every integrator; a reset on the very
    first step, at t = 0, is seen one step later). :attr:`reset` is that mask for both
    methods.
    """

    def __init__(
        self, models: list[mujoco.MjModel], nthread: int | None = None, method: str = "batch"
    ) -> None:
        if not models:
            raise InternalError("a batch needs at least one model")
        if method not in ("batch", "rollout"):
            raise InternalError(f"method={method!r}: expected 'batch' or 'rollout'")
        self.models = list(models)
        self.nbatch = len(self.models)
        # One thread by default: per-step calls pay more for thread hand-off than they gain
        # (bench/); campaigns parallelise across processes instead.
        nthread = max(1, nthread if nthread is not None else 1)
        self.datas = [mujoco.MjData(self.models[0]) for _ in range(nthread)]
        self._roller = mj_rollout.Rollout(nthread=nthread) if nthread > 1 else None
        self._state = np.empty((self.nbatch, 1, 5))
        self._ctrl = np.zeros((self.nbatch, 1, 3))
        self.timestep = np.array([m.opt.timestep for m in self.models])
        #: (B,) True where MuJoCo reset the simulation during the last step.
        self.reset = np.zeros(self.nbatch, dtype=bool)
        self._no_reset = np.zeros(self.nbatch, dtype=bool)
        self._no_reset.flags.writeable = False
        #: None when no simulation warned during the last step, else the (B,) mask.
        self.unstable: np.ndarray | None = None
        #: Simulation index -> the text of the MuJoCo warning that made it unstable.
        self.causes: dict[int, str] = {}
        self._mode = "rollout"
        self._batch: Any = None
        capture_mujoco_warnings()
        # The Batch is built on first use (it costs about 6 ms per simulation to check the
        # expanded fields): a compiled loop stepping its own C models never needs it.
        self._pending = nthread if method == "batch" else None

    @property
    def mode(self) -> str:
        """How the batch steps: ``"expanded"``, ``"models"`` or ``"rollout"`` (see the class
        docstring)."""
        self._ensure_batch()
        return self._mode

    def _ensure_batch(self) -> None:
        if self._pending is not None:
            nthread, self._pending = self._pending, None
            self._start_batch(nthread)

    def _start_batch(self, nthread: int) -> None:
        """Step through ``mujoco.batch.Batch`` when it exists and accepts these models."""
        try:
            from mujoco.batch import MODEL_FIELDS, Batch
        except ImportError:
            return
        models = self.models
        try:
            b = Batch(models[0], len(models), nthread=nthread)
            self._mode = "expanded" if _expand_params(b, models, MODEL_FIELDS) else "models"
            if self._mode == "models":
                b = Batch(models[0], len(models), nthread=nthread)
                b.set_models(models)
        except (ValueError, TypeError, RuntimeError):
            self._mode = "rollout"
            return
        self._batch = b
        self._time, self._qpos, self._qvel = b.bind("time"), b.bind("qpos"), b.bind("qvel")
        self._bctrl, self._qfrc = b.bind("ctrl"), b.bind("qfrc_applied")
        # (nsim, mjNWARNING, [lastinfo, number]), live: a simulation's own warning counters
        self._warning = b.warning
        self._warned = self._warning[:, :, 1]

    def step(
        self, state: np.ndarray, ctrl: np.ndarray, qfrc: np.ndarray | None = None
    ) -> np.ndarray:
        """Advance full-physics states (B, 5) by one step under ctrl (B,) and qfrc (B, 2).

        ``qfrc=None`` applies no generalised force on this step. The result is a new
        array (B, 5), not a view of an internal buffer.
        """
        state = np.ascontiguousarray(state, dtype=float)
        if state.shape != (self.nbatch, 5):
            raise InternalError(f"state has shape {state.shape}, expected ({self.nbatch}, 5)")
        self._ensure_batch()
        if self._batch is None:
            return self._step_rollout(state, ctrl, qfrc)
        self._time[:] = state[:, 0]
        self._qpos[:] = state[:, 1:3]
        self._qvel[:] = state[:, 3:5]
        self._bctrl[:, 0] = ctrl
        self._qfrc[:] = 0.0 if qfrc is None else qfrc
        self._batch.step()
        self.unstable = self._read_warnings() if self._warned.any() else None
        self.reset = self.unstable if self.unstable is not None else self._no_reset
        out = np.empty_like(state)
        out[:, 0] = self._time
        out[:, 1:3] = self._qpos
        out[:, 3:5] = self._qvel
        return out

    def live(self, state: np.ndarray) -> LiveStep:
        """The plant as rows a compiled loop reads and writes in place (:class:`LiveStep`),
        starting from full-physics states ``state`` (B, 5).

        On ``mujoco.batch`` the rows are the Batch's own state rows and the warning
        counters its own (no copies per step); on the ``rollout`` method they are a (B, 8)
        array copied through :meth:`step` and a (B, 1) flag. :attr:`causes` holds the
        warning texts after ``clear()``.
        """
        state = np.ascontiguousarray(state, dtype=float)
        if state.shape != (self.nbatch, 5):
            raise InternalError(f"state has shape {state.shape}, expected ({self.nbatch}, 5)")
        self._ensure_batch()
        if self._batch is None:
            rows = np.zeros((self.nbatch, 8))
            rows[:, :5] = state
            cols = np.arange(8)
            # laid out as the Batch's counters (int32, strided): one compiled signature
            flags = np.zeros((self.nbatch, 1, 2), dtype=np.int32)[:, :, 1]

            def step_rollout() -> None:
                rows[:, :5] = self.step(rows[:, :5], rows[:, 5], rows[:, 6:8])
                if self.unstable is not None:  # the texts are in causes already
                    flags[self.unstable, 0] = 1

            def clear_rollout() -> None:
                flags[:] = 0

            return LiveStep(rows, cols, flags, step_rollout, clear_rollout)
        self._time[:] = state[:, 0]
        self._qpos[:] = state[:, 1:3]
        self._qvel[:] = state[:, 3:5]
        rows = self._batch.state
        qpos, qvel, qfrc = self._qpos, self._qvel, self._qfrc
        views = (self._time, qpos[:, 0], qpos[:, 1], qvel[:, 0], qvel[:, 1],
                 self._bctrl[:, 0], qfrc[:, 0], qfrc[:, 1])  # fmt: skip
        base = rows.__array_interface__["data"][0]
        cols = np.array([(v.__array_interface__["data"][0] - base) // rows.itemsize
                         for v in views], dtype=np.int64)  # fmt: skip
        def clear_batch() -> None:
            self.unstable = self._read_warnings()

        return LiveStep(rows, cols, self._warned, self._batch.step, clear_batch)

    def _step_rollout(
        self, state: np.ndarray, ctrl: np.ndarray, qfrc: np.ndarray | None
    ) -> np.ndarray:
        self._ctrl[:, 0, 0] = ctrl
        self._ctrl[:, 0, 1:] = 0.0 if qfrc is None else qfrc
        kwargs = dict(control_spec=CONTROL_SPEC, nstep=1, state=self._state, skip_checks=True)
        if self._roller is not None:
            self._roller.rollout(self.models, self.datas, state, self._ctrl, **kwargs)
        else:
            mj_rollout.rollout(self.models, self.datas, state, self._ctrl, **kwargs)
        self.reset = self._state[:, 0, 0] != state[:, 0] + self.timestep
        self.unstable = self.reset if self.reset.any() else None
        if self.unstable is not None:
            text = MUJOCO_WARNINGS[-1] if MUJOCO_WARNINGS else "unstable simulation"
            for b in np.flatnonzero(self.reset):
                self.causes[int(b)] = f"MuJoCo reset the simulation: {text}"
        return self._state[:, 0, :].copy()

    def _read_warnings(self) -> np.ndarray:
        """The simulations whose warning counters rose, their texts in :attr:`causes`;
        the counters are cleared so that the next step's warnings are seen anew."""
        hit = self._warned.any(axis=1)
        for b in np.flatnonzero(hit):
            w = int(np.flatnonzero(self._warned[b])[0])
            self.causes[int(b)] = warning_cause(w, int(self._warning[b, w, 0]))
        self._warning[hit] = 0
        return hit


def warning_cause(w: int, info: int) -> str:
    """The cause text of MuJoCo warning ``w`` (``mjtWarning``) with its ``lastinfo``."""
    text = " ".join(str(mujoco.mju_warningText(w, info)).split())
    return ("MuJoCo reset the simulation: " if w in _RESET_WARNINGS else "MuJoCo: ") + text


def step_cause(model: mujoco.MjModel, row: np.ndarray) -> str:
    """The cause text of the first MuJoCo warning of one step of ``model`` from ``row``
    (8,): the full-physics state (time, qpos, qvel) and the inputs (ctrl, qfrc_applied),
    as a live row (:class:`LiveStep`) holds them before the step; the text
    :class:`BatchPlant` gives for that step (``"MuJoCo reset the simulation"`` when the
    step raises none)."""
    capture_mujoco_warnings()
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, np.ascontiguousarray(row[:5], dtype=float), STATE_SPEC)
    mujoco.mj_setState(model, data, np.ascontiguousarray(row[5:8], dtype=float), CONTROL_SPEC)
    mujoco.mj_step(model, data)
    for w in range(int(mujoco.mjtWarning.mjNWARNING)):
        if data.warning[w].number:
            return warning_cause(w, int(data.warning[w].lastinfo))
    return "MuJoCo reset the simulation"


@dataclass
class LiveStep:
    """A :class:`BatchPlant` as in-place rows for a compiled loop (:meth:`BatchPlant.live`).

    ``rows`` (B, k) float64, C-contiguous; ``cols`` (8,) the columns of, in order: the
    time, ``qpos[0]``, ``qpos[1]``, ``qvel[0]``, ``qvel[1]`` (the full-physics state), the
    voltage ``ctrl[0]`` and the generalised forces ``qfrc_applied[0:2]``. ``step()``
    advances every simulation by one time step from the rows' state and inputs. ``warn``
    (B, k) integers, live: nonzero in row b once MuJoCo warned on simulation b; ``clear()``
    records the warnings' texts in :attr:`BatchPlant.causes` (the text
    :meth:`BatchPlant.step` gives) and zeroes the counters.
    """

    rows: np.ndarray
    cols: np.ndarray
    warn: np.ndarray
    step: Callable[[], None]
    clear: Callable[[], None]


#: MuJoCo warnings on which it resets the simulation (mj_checkPos / Vel / Acc).
_RESET_WARNINGS = frozenset(
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC,
    )
)



def _field(model: mujoco.MjModel, name: str) -> np.ndarray | None:
    obj = model.opt if name.startswith("opt.") else model
    v = getattr(obj, name[4:] if name.startswith("opt.") else name, None)
    return None if v is None else np.asarray(v)


def _expand_params(b: Any, models: list[mujoco.MjModel], fields: Any) -> bool:
    """Make the fields in which ``models`` differ per-simulation in Batch ``b``; True when
    afterwards every field of every simulation equals its model's (bit for bit)."""
    ref = models[0]
    for name in fields:
        v0 = _field(ref, name)
        if v0 is None or v0.size == 0:
            continue
        maybe = [_field(m, name) for m in models]
        vals = [v for v in maybe if v is not None]
        if len(vals) != len(maybe) or any(v.shape != v0.shape for v in vals):
            return False
        if all(np.array_equal(v, v0) for v in vals[1:]):
            continue
        arr = b.expand(name)
        for i, v in enumerate(vals):
            arr[i] = v
    b.set_const()
    for name in fields:
        v0 = _field(ref, name)
        if v0 is None or v0.size == 0:
            continue
        got = b.expanded(name)
        for i, m in enumerate(models):
            want = _field(m, name)
            if want is None:
                return False
            have = v0 if got is None else got[i]
            if not np.array_equal(np.asarray(have).reshape(want.shape), want):
                return False
    return True
