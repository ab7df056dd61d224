"""What one engine call takes and gives: a batch's inputs, its signals window by window,
its control timing (:class:`ftc.control.timing.Timing`, in physics steps), and its output
(:func:`ftc.sim.engine.run_batch`).

Plain data shared by the engine's two loops, the numpy loop (:func:`ftc.sim.engine.run_numpy`)
and the compiled kernel (:mod:`ftc.sim.kernel`), so neither imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ftc.control.laws import LoopMatrices
from ftc.control.timing import Timing
from ftc.model.plant import BatchPlant
from ftc.sim.actuator import ActuatorArrays
from ftc.sim.sensing import Sensing


@dataclass
class SignalChunk:
    """The exogenous signals of a batch over steps ``k0 .. k1 - 1`` (K = k1 - k0)."""

    u: np.ndarray  # (B, K) nominal input
    d: np.ndarray  # (B, K, q) disturbance
    noise: np.ndarray | None  # (B, K, m) or None
    actuator: ActuatorArrays  # (B, K) arrays


class SignalSource:
    """Exogenous signals produced window by window (consecutive windows, in order), so a
    long run never holds (B, T) arrays. ``steps`` is the run's length T."""

    steps: int

    def chunk(self, k0: int, k1: int) -> SignalChunk:
        raise NotImplementedError


class ArraySignals(SignalSource):
    """A :class:`SignalSource` over precomputed (B, T, ...) arrays."""

    def __init__(
        self, u: np.ndarray, d: np.ndarray, noise: np.ndarray | None, actuator: ActuatorArrays
    ) -> None:
        self.u, self.d, self.noise, self.actuator = u, d, noise, actuator
        self.steps = u.shape[1]

    def chunk(self, k0: int, k1: int) -> SignalChunk:
        a = self.actuator
        act = ActuatorArrays(a.gain[:, k0:k1], a.add[:, k0:k1], a.stuck[:, k0:k1],
                             a.stuck_value[:, k0:k1], a.limit)  # fmt: skip
        noise = None if self.noise is None else self.noise[:, k0:k1]
        return SignalChunk(self.u[:, k0:k1], self.d[:, k0:k1], noise, act)


@dataclass
class BatchInputs:
    """Everything the engine needs for a batch of B scenarios, as plain arrays.

    The exogenous signals come either as whole-run arrays (``u``, ``d``, ``noise``,
    ``actuator``) or, for long runs, from ``signals`` window by window (then the arrays
    may be None); :func:`ftc.suite.batch.prepare` gives a ``signals`` source.
    """

    plant: BatchPlant
    mats: LoopMatrices
    R: np.ndarray  # (n, q) disturbance distribution, shared
    Jm: np.ndarray  # (B,) plant rotor inertias (for the disturbance torques)
    Jl: np.ndarray  # (B,)
    u: np.ndarray | None  # (B, T) nominal input
    d: np.ndarray | None  # (B, T, q) disturbance
    noise: np.ndarray | None  # (B, T, m) or None
    actuator: ActuatorArrays | None
    controller_on: np.ndarray  # (B,) bool
    derivative: np.ndarray  # (B,) of "model" | "ideal" | "filtered"
    tau: np.ndarray  # (B,) derivative filter time constant
    dt: float
    window_start: np.ndarray  # (B,)
    x0: np.ndarray = field(default_factory=lambda: np.zeros((1, 4)))
    signals: SignalSource | None = None
    #: (D (B, n), b (B,)) of the equivalent actuator-channel fault
    #: (:class:`ftc.sim.metrics.MetricAccumulator`); None: the plant is the design model.
    fault_map: tuple[np.ndarray, np.ndarray] | None = None
    #: (B,) bool: the limit-aware law (:mod:`ftc.control.antiwindup`) runs; None: none does.
    anti_windup: np.ndarray | None = None
    #: Sensor faults, triggered faults and detection (:class:`ftc.sim.sensing.Sensing`);
    #: None: none of them (no work done). Triggered actuator faults are written into the
    #: signal windows' actuator arrays.
    sensing: Sensing | None = None
    #: The control period and the delays, shared by the batch (default: the paper's loop,
    #: the controller at every physics step, no delay).
    timing: Timing = field(default_factory=Timing)

    def source(self) -> SignalSource:
        if self.signals is not None:
            return self.signals
        if self.u is None or self.d is None or self.actuator is None:
            raise ValueError("BatchInputs needs either signals or the u, d and actuator arrays")
        return ArraySignals(self.u, self.d, self.noise, self.actuator)


#: Steps per signal window: bounds the memory of the signals at B x CHUNK, whatever T.
CHUNK = 1000


@dataclass
class BatchOutput:
    metrics: list[dict[str, float]]
    diverged_at: np.ndarray  # (B,), NaN when the run completed
    trajectory: dict[str, np.ndarray] | None  # columns (B, T) when recorded
    #: Why each run was stopped ("" when it completed), see :func:`divergence_cause`.
    diverged_cause: list[str] = field(default_factory=list)
    #: Per run, what the limit-aware law recorded as (t, level, text): the fault exceeding
    #: the actuator's authority, a stuck actuator detected.
    events: list[list[tuple[float, str, str]]] = field(default_factory=list)
    #: (B, 3n + 2p + nI + m): per run, the largest magnitude over the run of every internal
    #: state of the controller, in the order of :data:`INTERNAL_STATES` (up to its stop).
    internal_max: np.ndarray | None = None


#: The blocks of :attr:`BatchOutput.internal_max`: the reference model x_r (n), the
#: observer state z (n), q = fhat - Gamma Phi e_y (p), the integral x_I (nI), the
#: derivative filter (m), the fault estimate fhat (p) and the estimate xhat (n).
INTERNAL_STATES = ("x_r", "z", "q", "x_I", "derivative_filter", "fhat", "xhat")
