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
