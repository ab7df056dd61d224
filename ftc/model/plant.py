"""The "true" plant: the MJCF flexible joint robot, with parameters swapped through MjSpec.

State mapping (documented in ``docs/model.md``)::

    x = [theta_m, omega_m, theta_l, omega_l] = [qpos[0], qvel[0], qpos[1], qvel[1]]

The MuJoCo full-physics state used by ``rollout`` is ``[time, qpos0, qpos1, qvel0, qvel1]``.
``ctrl`` is the motor voltage; ``qfrc_applied`` carries generalised torques used to realise
the velocity rows of the disturbance R d (see :mod:`ftc.model.disturbance`).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from ftc import FTCError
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
    """A batch of MuJoCo plants (one model per scenario, possibly different) stepped together.

    Each :meth:`step` advances every scenario by one time step with its own control voltage
    and applied generalised forces, through ``mujoco.rollout`` (multi-threaded, no Python
    loop over scenarios).

    ``rollout`` clears a data's warning counters for each scenario, so they cannot say
    which scenario MuJoCo reset; the time stamp can: a reset sets ``time`` to 0 before the
    step, so the step ends at ``dt`` instead of ``t + dt`` (bit-exact otherwise, checked
    for every integrator). :attr:`reset` holds that per scenario after each step (a reset
    on the very first step, at t = 0, is seen one step later).
    """

    def __init__(self, models: list[mujoco.MjModel], nthread: int | None = None) -> None:
        if not models:
            raise FTCError("a batch needs at least one model")
        self.models = list(models)
        self.nbatch = len(self.models)
        # One thread by default: per-step rollout calls pay more for thread hand-off than
        # they gain (measured in bench/); campaigns parallelise across processes instead.
        nthread = max(1, nthread if nthread is not None else 1)
        self.datas = [mujoco.MjData(self.models[0]) for _ in range(nthread)]
        self._roller = mj_rollout.Rollout(nthread=nthread) if nthread > 1 else None
        self._state = np.empty((self.nbatch, 1, 5))
        self._ctrl = np.zeros((self.nbatch, 1, 3))
        self.timestep = np.array([m.opt.timestep for m in self.models])
        #: (B,) True where MuJoCo reset the simulation during the last step.
        self.reset = np.zeros(self.nbatch, dtype=bool)
        capture_mujoco_warnings()

    def step(
        self, state: np.ndarray, ctrl: np.ndarray, qfrc: np.ndarray | None = None
    ) -> np.ndarray:
        """Advance full-physics states (B, 5) by one step under ctrl (B,) and qfrc (B, 2).

        ``qfrc=None`` applies no generalised force on this step. The result is a new
        array (B, 5), not a view of an internal buffer.
        """
        state = np.ascontiguousarray(state, dtype=float)
        if state.shape != (self.nbatch, 5):
            raise FTCError(f"state has shape {state.shape}, expected ({self.nbatch}, 5)")
        self._ctrl[:, 0, 0] = ctrl
        self._ctrl[:, 0, 1:] = 0.0 if qfrc is None else qfrc
        kwargs = dict(control_spec=CONTROL_SPEC, nstep=1, state=self._state, skip_checks=True)
        if self._roller is not None:
            self._roller.rollout(self.models, self.datas, state, self._ctrl, **kwargs)
        else:
            mj_rollout.rollout(self.models, self.datas, state, self._ctrl, **kwargs)
        self.reset = self._state[:, 0, 0] != state[:, 0] + self.timestep
        return self._state[:, 0, :].copy()
