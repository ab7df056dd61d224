"""From solved LMI matrices to a gains file: the steps every design method shares.

Both :func:`ftc.synthesis.design.design_gains` and
:func:`ftc.synthesis.theorem1.design_theorem1` end with ``E_k`` (the observer's output
injection), ``Phi_k`` and the controller gains; the rest of the observer (7) follows from
them and ``[T1 T2] = [I_n; C]^+`` (24) in the same way (:func:`observer_matrices`):

    N_k = T1 A_k + E_k C   (30), (51)
    L_k = N_k T2 - E_k     (28), (52)
    G_k = T1 B_k           (31), (53)

and :func:`assemble_gains` puts everything into a :class:`~ftc.control.gains.Gains` with the
matched fault gain ``K_f = I`` of both methods and the provenance keys every design writes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ftc.control.gains import Gains
from ftc.model.ts import TSModel
from ftc.synthesis import lmi


@dataclass(frozen=True)
class ObserverMatrices:
    """The vertex matrices of the observer (7) recovered from ``E_k``.

    Attributes
    ----------
    N
        ``N_k = T1 A_k + E_k C`` (30), shape (h, n, n).
    L
        ``L_k = N_k T2 - E_k`` (28), shape (h, n, m).
    G
        ``G_k = T1 B_k`` (31), shape (h, n, p).
    """

    N: np.ndarray
    L: np.ndarray
    G: np.ndarray


def observer_matrices(
    ts_model: TSModel, T1: np.ndarray, T2: np.ndarray, E: np.ndarray
) -> ObserverMatrices:
    """Recover ``N_k``, ``L_k``, ``G_k`` of the observer (7) from its output injection.

    Parameters
    ----------
    ts_model
        Design model (vertices ``A_k``, ``B_k`` and ``C``).
    T1, T2
        ``[T1 T2] = [I_n; C]^+`` (24), from :func:`ftc.synthesis.design.observer_split`.
    E
        ``E_k`` stacked on a leading vertex axis, shape (h, n, m).

    Returns
    -------
    ObserverMatrices
        ``N`` (30), ``L`` (28) and ``G`` (31), stacked like ``E``.
    """
    A, B, C = ts_model.A, ts_model.B, ts_model.C
    h = B.shape[0]
    N = np.stack([T1 @ A[k] + E[k] @ C for k in range(h)])
    L = np.stack([N[k] @ T2 - E[k] for k in range(h)])
    G = np.stack([T1 @ B[k] for k in range(h)])
    return ObserverMatrices(N=N, L=L, G=G)


def gain_sizes(**matrices: np.ndarray) -> dict[str, float]:
    """Largest absolute entry of each matrix, in the order given (``max_abs_gain``).

    Parameters
    ----------
    **matrices
        Name -> matrix (any shape), e.g. ``KP=..., L=...``.

    Returns
    -------
    dict
        Name -> ``max |entry|`` as a float.
    """
    return {name: float(np.abs(M).max()) for name, M in matrices.items()}


def assemble_gains(
    ts_model: TSModel,
    T1: np.ndarray,
    T2: np.ndarray,
    observer: ObserverMatrices,
    *,
    Phi: np.ndarray,
    Gamma: np.ndarray,
    sigma: float,
    KP: np.ndarray,
    KI: np.ndarray,
    KD: np.ndarray,
    H_int: np.ndarray,
    name: str,
    settings: dict[str, Any],
    provenance: dict[str, Any],
) -> Gains:
    """The gains of the observer (7) and the PID-FTTC law (8) from a solved design.

    Parameters
    ----------
    ts_model
        Design model; its ``C`` is copied into the gains.
    T1, T2
        ``[T1 T2] = [I_n; C]^+`` (24).
    observer
        ``N``, ``L``, ``G`` from :func:`observer_matrices`.
    Phi, Gamma, sigma
        Adaptation law (7): ``Phi`` stacked (h, p, m), ``Gamma`` (p, p), ``sigma``.
    KP, KI, KD
        Controller gains of (8), stacked (h, p, m), (h, p, nI), (h, p, m).
    H_int
        Integral channel(s) ``x_I' = H_int e_yr``, (nI, m).
    name, settings
        As stored in the gains file.
    provenance
        The method's own provenance keys; the solver, library versions and creation time
        every design records (:func:`ftc.synthesis.lmi.provenance_stamp`) are appended.

    Returns
    -------
    Gains
        With ``K_f = I`` at every vertex (matched fault, both methods).
    """
    h, _, p = ts_model.B.shape
    return Gains(
        C=ts_model.C.copy(),
        T1=T1,
        T2=T2,
        N=observer.N,
        L=observer.L,
        G=observer.G,
        Phi=Phi,
        Gamma=Gamma,
        sigma=float(sigma),
        KP=KP,
        KI=KI,
        KD=KD,
        Kf=np.stack([np.eye(p)] * h),
        H_int=H_int,
        name=name,
        settings=settings,
        provenance={**provenance, **lmi.provenance_stamp()},
    )
