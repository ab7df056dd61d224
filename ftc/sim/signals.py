"""Exogenous signals of the paper's scenario: the nominal input u(t) and disturbance d(t).

Section 4.2: ``u(t) = 0.1 sin(1.5 t)`` and d(t) a zero-mean, unit-variance Gaussian signal.
The paper does not say how often d is drawn; here it is held over a documented period
(default 10 ms, as in ``paper-errata.md``), drawn from a per-scenario seeded generator,
so the same seed gives the same signal bit for bit. Measurement noise (zero by default)
is drawn from an independent stream of the same seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INPUT_KINDS = ("sinusoid", "step", "zero")
DISTURBANCE_KINDS = ("gaussian", "none")


@dataclass(frozen=True)
class InputSpec:
    """Nominal input: ``offset + amplitude sin(frequency t + phase)`` (sinusoid),
    ``amplitude`` from ``start`` on (step), or zero."""

    type: str = "sinusoid"
    amplitude: float = 0.1
    frequency: float = 1.5
    phase: float = 0.0
    offset: float = 0.0
    start: float = 0.0

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        if self.type == "sinusoid":
            return self.offset + self.amplitude * np.sin(self.frequency * t + self.phase)
        if self.type == "step":
            return np.where(t >= self.start, self.offset + self.amplitude, self.offset)
        return np.zeros_like(t)


@dataclass(frozen=True)
class DisturbanceSpec:
    """Gaussian disturbance with standard deviation ``std`` held over ``period`` seconds."""

    type: str = "gaussian"
    std: float = 1.0
    period: float = 0.01


def streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent generators for the disturbance and the measurement noise of one seed."""
    ss = np.random.SeedSequence(seed)
    d_seq, n_seq = ss.spawn(2)
    return np.random.default_rng(d_seq), np.random.default_rng(n_seq)


def disturbance_signal(
    spec: DisturbanceSpec, t: np.ndarray, rng: np.random.Generator, q: int = 1
) -> np.ndarray:
    """d(t) on the grid t (T,), shape (T, q), piecewise constant over ``spec.period``."""
    if spec.type == "none" or spec.std == 0.0:
        return np.zeros((t.shape[0], q))
    dt = t[1] - t[0] if t.shape[0] > 1 else spec.period
    hold = max(1, int(round(spec.period / dt)))
    nblocks = -(-t.shape[0] // hold)
    draws = spec.std * rng.standard_normal((nblocks, q))
    return np.repeat(draws, hold, axis=0)[: t.shape[0]]


def noise_signal(std: np.ndarray, T: int, rng: np.random.Generator) -> np.ndarray | None:
    """Measurement noise (T, m) with per-output standard deviations, or None if all zero."""
    std = np.asarray(std, dtype=float)
    if not np.any(std):
        return None
    return rng.standard_normal((T, std.shape[0])) * std


class DisturbanceStream:
    """d(t) in consecutive windows of steps, equal to :func:`disturbance_signal` on the
    whole grid (the same draws from the same generator, in the same order).

    Parameters
    ----------
    spec
        The disturbance.
    dt
        Step [s]; with ``steps == 1`` the hold is one step, as in :func:`disturbance_signal`.
    steps
        Number of steps of the run.
    rng
        The disturbance generator of the scenario (:func:`streams`).
    q
        Number of disturbance channels.
    """

    def __init__(
        self, spec: DisturbanceSpec, dt: float, steps: int, rng: np.random.Generator, q: int = 1
    ) -> None:
        self.q = q
        self.zero = spec.type == "none" or spec.std == 0.0
        step = dt if steps > 1 else spec.period
        self.hold = max(1, int(round(spec.period / step)))
        self.std = spec.std
        self.rng = rng
        self._blocks = np.empty((0, q))  # drawn blocks not yet fully used
        self._first = 0  # index of the first block in _blocks
        self._next = 0  # next step to produce

    @property
    def position(self) -> int:
        """The next step this stream produces."""
        return self._next

    def window(self, k0: int, k1: int) -> np.ndarray:
        """d for steps ``k0 .. k1 - 1`` (T_window, q); windows must follow each other."""
        if k0 != self._next:
            raise ValueError(f"disturbance windows must be consecutive (at {self._next}, not {k0})")
        self._next = k1
        if self.zero:
            return np.zeros((k1 - k0, self.q))
        b0, b1 = k0 // self.hold, -(-k1 // self.hold)
        have = self._first + self._blocks.shape[0]
        if b1 > have:
            new = self.std * self.rng.standard_normal((b1 - have, self.q))
            self._blocks = np.concatenate([self._blocks, new])
        blocks = self._blocks[b0 - self._first : b1 - self._first]
        out = np.repeat(blocks, self.hold, axis=0)[k0 - b0 * self.hold : k1 - b0 * self.hold]
        keep = (k1 - 1) // self.hold  # the block holding the last step may continue
        self._blocks = self._blocks[keep - self._first :]
        self._first = keep
        return out


class NoiseStream:
    """Measurement noise in consecutive windows, equal to :func:`noise_signal` on the whole
    run (rows drawn in order from the same generator); ``None`` windows when all-zero."""

    def __init__(self, std: np.ndarray, rng: np.random.Generator) -> None:
        self.std = np.asarray(std, dtype=float)
        self.rng = rng
        self.zero = not np.any(self.std)

    def window(self, k0: int, k1: int) -> np.ndarray | None:
        if self.zero:
            return None
        return self.rng.standard_normal((k1 - k0, self.std.shape[0])) * self.std
