"""How the disturbance term R d(t) of (6) is realised on the MuJoCo plant.

R d(t) has entries on position rows (theta_m' and theta_l'), which no force can produce.
The plant realises it by splitting each step of length dt, with d held over the step:

* velocity rows (omega_m, omega_l) as applied generalised torques
  ``qfrc_applied = M [R_2 d, R_4 d]`` with ``M = diag(Jm, Jl)``, integrated by MuJoCo's
  RK4 together with the rest of (123);
* position rows (theta_m, theta_l) as an increment ``[R_1 d, R_3 d] dt`` added to qpos
  after the step (first-order Lie splitting; the split error is O(dt) * |R_pos d| over a
  run, about 1e-5 rad for the paper's R and unit-variance d).

Any model compared with the plant (the shadow T-S model of :mod:`ftc.sim.mismatch`) uses the
same split, so that the comparison measures the model, not the splitting.
"""

from __future__ import annotations

import numpy as np

#: State rows that are positions / velocities in x = [theta_m, omega_m, theta_l, omega_l].
POSITION_ROWS = (0, 2)
VELOCITY_ROWS = (1, 3)


def velocity_accel(R: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Generalised accelerations (B, 2) that R d adds to (omega_m', omega_l')."""
    return np.asarray(d) @ np.asarray(R)[list(VELOCITY_ROWS)].T


def disturbance_qfrc(
    R: np.ndarray, d: np.ndarray, Jm: float | np.ndarray, Jl: float | np.ndarray
) -> np.ndarray:
    """Applied generalised torques (B, 2) on (theta_m, theta_l) realising R's velocity rows.

    ``Jm`` and ``Jl`` may be scalars or arrays of shape (B,) (one plant per scenario).
    """
    acc = velocity_accel(R, d)
    return acc * np.stack(np.broadcast_arrays(Jm, Jl), axis=-1)


def position_increment(R: np.ndarray, d: np.ndarray, dt: float) -> np.ndarray:
    """State increment (B, 4) realising R's position rows over one held step of length dt."""
    d = np.atleast_2d(d)
    inc = np.zeros((d.shape[0], 4))
    inc[:, list(POSITION_ROWS)] = dt * (d @ np.asarray(R)[list(POSITION_ROWS)].T)
    return inc
