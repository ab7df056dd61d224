"""The MJCF plant linearised at rest, and how far it is from the T-S vertices.

At rest (``x = 0``, ``u = 0``) the premise of the T-S model is ``xi = sin(x3)/x3 = 1``, its
upper bound, so the linearisation of (123) there is vertex 1, ``(A_1, B_1)``, exactly. The
MuJoCo plant compiled from the same parameters must give the same matrices: its equations of
motion are (123) term by term (``docs/model.md``, section 3). :func:`linearise_at_rest`
differentiates the plant itself (MuJoCo's ``qacc`` after ``mj_forward``), not (123), and
:func:`vertex_mismatch` compares the result with every vertex; ``ftc model`` prints the
mismatch with vertex 1 as its check of the plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ftc.model.plant import get_x, set_x
from ftc.model.ts import TSModel

#: Index of the vertex the plant at rest sits on: ``xi(0) = 1 = hi`` is vertex 1.
REST_VERTEX = 0

#: Default perturbation of each state component and of the control (central differences).
EPS = 1e-6


@dataclass(frozen=True)
class Linearisation:
    """Continuous-time ``x' = A x + B u`` of the plant about rest.

    Attributes
    ----------
    A
        Jacobian (4, 4) of ``x'`` with respect to ``x = [theta_m, omega_m, theta_l, omega_l]``
        at ``x = 0``, ``u = 0``.
    B
        Jacobian (4, 1) of ``x'`` with respect to the control ``u`` [V] there.
    """

    A: np.ndarray
    B: np.ndarray


def linearise_at_rest(model: mujoco.MjModel, eps: float = EPS) -> Linearisation:
    """Linearise the compiled plant at rest by central differences of MuJoCo's ``qacc``.

    Each state component and the control are perturbed by ``+-eps`` about ``x = 0``,
    ``u = 0``; ``x' = [omega_m, qacc_0, omega_l, qacc_1]`` is evaluated by ``mj_forward``
    from a reset state. For the plant of ``docs/model.md`` the result is the Jacobian of
    (123) at rest, i.e. vertex 1 of the T-S model.

    Parameters
    ----------
    model
        Compiled plant (``x = [qpos0, qvel0, qpos1, qvel1]``, one actuator), e.g. from
        :func:`ftc.model.plant.load_model`.
    eps
        Perturbation of each state component and of the control.

    Returns
    -------
    Linearisation
        ``A`` (4, 4) and ``B`` (4, 1).
    """
    data = mujoco.MjData(model)

    def xdot(x: np.ndarray, u: float) -> np.ndarray:
        mujoco.mj_resetData(model, data)
        set_x(data, x)
        data.ctrl[0] = u
        mujoco.mj_forward(model, data)
        v = get_x(data)
        return np.array([v[1], data.qacc[0], v[3], data.qacc[1]])

    A = np.empty((4, 4))
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = eps
        A[:, j] = (xdot(dx, 0.0) - xdot(-dx, 0.0)) / (2 * eps)
    B = ((xdot(np.zeros(4), eps) - xdot(np.zeros(4), -eps)) / (2 * eps)).reshape(4, 1)
    return Linearisation(A=A, B=B)


def vertex_mismatch(lin: Linearisation, ts: TSModel) -> np.ndarray:
    """Largest entry-wise difference between a linearisation and each T-S vertex.

    Parameters
    ----------
    lin
        The plant's linearisation at rest (:func:`linearise_at_rest`).
    ts
        The T-S model of (123) (section 4.1); ``ts.A[i]``, ``ts.B[i]`` is vertex ``i + 1``.

    Returns
    -------
    numpy.ndarray
        Shape (h,): ``max(max|A - A_i|, max|B - B_i|)`` for every vertex ``i``. The entry at
        :data:`REST_VERTEX` is the plant's departure from (123) at rest (round-off for the
        shipped plant).
    """
    return np.array(
        [
            max(np.abs(lin.A - ts.A[i]).max(), np.abs(lin.B - ts.B[i]).max())
            for i in range(ts.n_vertices)
        ]
    )
