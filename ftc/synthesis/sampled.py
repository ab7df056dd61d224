"""The sampled-data loop at a control period: its one-period map, frozen memberships.

The paper's loop (5)-(8) is continuous. The engine implements it at a control period
``Ts = N dt`` (``docs/closed_loop.md``, ``docs/sampled.md``): at each control instant
``t_k = k Ts`` the controller reads a measurement ``y`` (taken ``d_y`` periods earlier),
computes ``xhat``, ``e_y``, ``fhat``, ``e_yr`` and the law (8) with the causal model-based
derivative (its algebraic loop solved exactly, ``Delta = I + K_D C B``), and sends ``u_c``,
held (zero-order hold) and applied ``d_u`` periods later; the software states
``[x_r; z; q]`` (reference model (5), observer (7) and ``q = fhat - Gamma Phi e_y``)
advance by ONE explicit RK4 step of size ``Ts`` of their affine dynamics with ``y``, ``u``,
``u_c`` held, and the integral by forward Euler, ``x_I += Ts H_int e_yr``.

With the memberships frozen at a value ``mu`` (a vertex of the T-S model, or a point of a
grid on the simplex) every piece is linear, and one period is an exact linear map:

* the plant ``x' = A(mu) x + B (u_act + f) + R d`` (6) over the period with a piecewise
  constant input: ``expm`` of the Van Loan block ``[[A, [B R]], [0, 0]]`` per segment
  (segments begin where a delayed command arrives and where a delayed measurement is
  taken; both are whole physics steps, so the map is exact);
* the software: ``Phi_RK4 = I + hM + (hM)^2/2 + (hM)^3/6 + (hM)^4/24`` and its input
  matrix ``h (I + hM/2 + (hM)^2/6 + (hM)^3/24)``, ``h = Ts``, exactly what
  :func:`ftc.control.laws.rk4_affine` computes for ``x' = M x + c``;
* delays: the state is augmented with the past commands and the past measurements.

Coordinates. The raw state is ``S = (x, x_r, z, q, x_I, past commands, past
measurements)``; the map is then written in ``zeta = (e_t, x_I, e_s, e_f, u_c[k-1..],
eps[..])`` and ``x_r``, with ``e_t = x_r - x`` (11), ``e_s = x - xhat = T1 x - z`` (23),
``e_f = f - q - Gamma Phi C e_s`` (the fault-estimation error ``f - fhat`` when the
measurement is not delayed, since then ``e_y = C e_s``) and ``eps_j = C x_r - m_j`` for a
buffered measurement ``m_j``. The reference model runs open loop (nothing feeds back into
it), so in these coordinates the map is block triangular::

    [zeta; x_r]+ = [[A_cl, B_xr], [0, A_ref]] [zeta; x_r] + (exogenous u, f, d)

and its eigenvalues are those of ``A_cl`` (the stability question) and of the RK4
reference model ``A_ref`` (slow open-loop modes, 0.024 1/s, which no feedback moves).
``B_xr`` is the residual map from the reference state into the errors: zero in the
continuous loop (``x_r`` cancels there), here of the order of the period (RK4 against the
exact plant, the held measurement inside the observer, the lag of a delayed measurement).
It is reported, not certified.

Departures from the paper: the paper has no period and no delay. The vertex set is the
frozen-membership one (memberships held over each period, as the engine holds the blended
matrices between control instants); the one-period map is not affine in ``mu`` (matrix
exponentials), so the continuous certificate's mixed vertices ``(i, j, k)`` have no exact
discrete counterpart: the certificate covers arbitrary switching between the maps of a
membership grid (vertices included), see :mod:`ftc.synthesis.sampled_certificate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ftc import FTCError
from ftc.control import laws
from ftc.control.gains import Gains
from ftc.control.timing import Timing as EngineTiming
from ftc.control.timing import whole_steps
from ftc.model.ts import TSModel
from ftc.synthesis.error_system import check_inputs, membership_grid, state_order

#: Discretisations of the software states over a period (:class:`Timing`).
SOFTWARE_STEPS = laws.DISCRETISATIONS


@dataclass(frozen=True)
class Timing:
    """Control period and delays of the sampled loop (the engine's ``[controller]`` keys).

    Attributes
    ----------
    period
        Control period ``Ts`` [s], a whole number ``N`` of physics steps.
    dt
        Physics step [s] (MuJoCo's); only delays' fractional parts depend on it.
    input_delay, measurement_delay
        Delays in control periods; an integer, or a fraction when ``delay * N`` is a whole
        number of physics steps (then the map is exact).
    software
        How the software states advance over a period: ``"rk4"`` (one explicit RK4 step,
        the engine's default) or ``"exact"`` (the matrix exponential of their affine
        dynamics with the inputs held; what RK4 approximates, to tell the integrator's
        share of a degradation from the sampling's).
    """

    period: float
    dt: float = 1e-3
    input_delay: float = 0.0
    measurement_delay: float = 0.0
    software: str = "rk4"

    def __post_init__(self) -> None:
        if self.software not in SOFTWARE_STEPS:
            raise FTCError(
                f"software={self.software!r}: expected one of {', '.join(SOFTWARE_STEPS)}"
            )
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise FTCError(f"dt={self.dt!r} must be a positive time step [s]")
        if not (math.isfinite(self.period) and self.period > 0):
            raise FTCError(f"period={self.period!r} must be a positive time [s]")
        n = whole_steps(self.period / self.dt)
        if n is None:
            raise FTCError(
                f"period={self.period:g} s is not a whole number of physics steps "
                f"(dt = {self.dt:g} s)"
            )
        if n < 1:
            raise FTCError(f"period={self.period:g} s is shorter than dt = {self.dt:g} s")
        for name in ("input_delay", "measurement_delay"):
            d = getattr(self, name)
            if not (math.isfinite(d) and d >= 0):
                raise FTCError(f"{name}={d!r} must be a number of control periods >= 0")
            if d > 100:
                raise FTCError(f"{name}={d:g} periods: at most 100")
            if whole_steps(d * n) is None:
                raise FTCError(
                    f"{name}={d:g} periods is {d * n:g} physics steps of {self.dt:g} s: not a "
                    "whole number, so the delay cannot be represented exactly"
                )

    @property
    def engine(self) -> EngineTiming:
        """The same timing in physics steps, as the engine runs it
        (:meth:`ftc.control.timing.Timing.from_seconds`)."""
        return EngineTiming.from_seconds(
            self.period, self.dt, self.measurement_delay, self.input_delay, self.software
        )

    @property
    def steps(self) -> int:
        """``N = Ts / dt``."""
        return self.engine.period_steps

    def split(self, delay_steps: int) -> tuple[int, int]:
        """``(D, r)``: whole periods and remaining physics steps of a delay of
        ``delay_steps`` physics steps (:attr:`engine`'s ``input_steps`` or
        ``measurement_steps``)."""
        return divmod(delay_steps, self.steps)


def rk4_matrices(M: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Psi)`` of one RK4 step of ``x' = M x + c``: ``x+ = Phi x + Psi c``.

    ``Phi = I + hM + (hM)^2/2 + (hM)^3/6 + (hM)^4/24``, ``Psi = h (I + hM/2 + (hM)^2/6 +
    (hM)^3/24)``: the exact polynomial form of :func:`ftc.control.laws.rk4_affine`.
    """
    eye = np.eye(M.shape[0])
    H = h * M
    H2 = H @ H
    H3 = H2 @ H
    Phi = eye + H + H2 / 2 + H3 / 6 + H3 @ H / 24
    Psi = h * (eye + H / 2 + H2 / 6 + H3 / 24)
    return Phi, Psi


def software_matrix(
    A: np.ndarray, N: np.ndarray, F: np.ndarray, GPhiC: np.ndarray, sigma: float
) -> np.ndarray:
    """``M`` of the software states ``[x_r; z; q]`` with ``y``, ``u``, ``u_c`` held: the
    engine's ``Mfull`` (:func:`ftc.control.laws.software_matrix`, here for one run),
    ``blockdiag(A, [[N - F Gamma Phi C, F], [-sigma Gamma Phi C, 0]])``, from
    ``z' = N z + G u_c + L y + F fhat``, ``fhat = q + Gamma Phi e_y``,
    ``e_y = (I - C T2) y - C z`` and ``q' = sigma Gamma Phi e_y`` ((7))."""
    n, p = A.shape[0], F.shape[1]
    M = np.zeros((1, 2 * n, 2 * n))
    M[0, :n, :n], M[0, n:, n:] = A, N
    out = np.zeros((1, 2 * n + p, 2 * n + p))
    return laws.software_matrix(M, F[None], GPhiC[None], np.array([sigma]), out)[0]


def rk4_stable_step(eigs: np.ndarray, h_max: float = 1.0) -> float:
    """Largest step ``h`` with ``|R(lambda h)| <= 1`` for every eigenvalue, ``R(z) = 1 + z +
    z^2/2 + z^3/6 + z^4/24`` (RK4's stability function), by scanning and bisection: where
    explicit RK4 of ``x' = M x`` stops being stable on its own (real axis: ``-2.785 / h``)."""

    def ok(h: float) -> bool:
        z = np.asarray(eigs, dtype=complex) * h
        return bool(np.all(np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) <= 1 + 1e-12))

    grid = np.linspace(0, h_max, 2001)[1:]
    bad = [h for h in grid if not ok(h)]
    if not bad:
        return h_max
    lo, hi = (grid[grid < bad[0]].max() if np.any(grid < bad[0]) else 0.0), bad[0]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def zoh(A: np.ndarray, Bg: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order hold over ``length``: ``expm`` of ``[[A, Bg], [0, 0]] length``
    (Van Loan), returns ``(e^{A L}, int_0^L e^{A s} ds Bg)``."""
    n, k = Bg.shape
    blk = np.zeros((n + k, n + k))
    blk[:n, :n] = A
    blk[:n, n:] = Bg
    E = expm(blk * length)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class PeriodMap:
    """One control period as a linear map, at one membership vector.

    Attributes
    ----------
    raw, raw_w
        ``S+ = raw S + raw_w w`` in the raw coordinates ``raw_order``, exogenous
        ``w = (u, f, d)`` held over the period.
    A, B_xr, A_ref
        Blocks of the map in ``(zeta, x_r)`` (module docstring): ``A`` on ``zeta``, the
        residual ``B_xr`` from ``x_r`` into ``zeta``, the RK4 reference model ``A_ref``.
    Bw, Bdw
        Exogenous columns on ``zeta`` (``w`` held) and of its increment over the period
        (``w[k+1] - w[k]``: only ``f`` enters, through ``e_f = f - ...``).
    T
        ``[zeta; x_r] = T S + Tw w``: the change of coordinates (``T`` square).
    """

    raw: np.ndarray
    raw_w: np.ndarray
    A: np.ndarray
    B_xr: np.ndarray
    A_ref: np.ndarray
    Bw: np.ndarray
    Bdw: np.ndarray
    T: np.ndarray
    Tw: np.ndarray


@dataclass(frozen=True)
class Layout:
    """Index ranges of the raw state and of ``zeta``, for given sizes and delays."""

    n: int
    m: int
    p: int
    nI: int
    q: int
    lu: int  # past commands held
    lw: int  # past measurements held
    d_u: tuple[int, int]
    d_y: tuple[int, int]

    @property
    def raw_size(self) -> int:
        return 3 * self.n + self.p + self.nI + self.p * self.lu + self.m * self.lw

    @property
    def w_size(self) -> int:
        return 1 + self.p + self.q

    def raw_slices(self) -> dict[str, slice]:
        n, p, nI = self.n, self.p, self.nI
        o = 3 * n + p + nI
        return {
            "x": slice(0, n),
            "x_r": slice(n, 2 * n),
            "z": slice(2 * n, 3 * n),
            "q": slice(3 * n, 3 * n + p),
            "x_I": slice(3 * n + p, o),
            "ubuf": slice(o, o + p * self.lu),
            "wbuf": slice(o + p * self.lu, self.raw_size),
        }


def layout(ts: TSModel, gains: Gains, timing: Timing) -> Layout:
    """Sizes and buffer lengths: ``D_u (+1 when fractional)`` commands, ``D_y`` (``+1``
    when fractional) measurements."""
    h, n, p = ts.B.shape
    D_u, r_u = timing.split(timing.engine.input_steps)
    D_y, r_y = timing.split(timing.engine.measurement_steps)
    return Layout(
        n=n,
        m=gains.C.shape[0],
        p=p,
        nI=gains.H_int.shape[0],
        q=ts.R.shape[2],
        lu=D_u + (1 if r_u else 0),
        lw=D_y + (1 if r_y else 0),
        d_u=(D_u, r_u),
        d_y=(D_y, r_y),
    )


def sampled_state_order(lay: Layout) -> tuple[str, ...]:
    """Names of ``zeta``: the continuous error system's, then the buffers."""
    names = state_order(lay.n, lay.nI, lay.p)
    buf_u = tuple(f"u_c[k-{j + 1}]:{r}" for j in range(lay.lu) for r in range(lay.p))
    buf_w = tuple(f"eps[{j}]:{r}" for j in range(lay.lw) for r in range(lay.m))
    return (*names, *buf_u, *buf_w)


def _blend(mu: np.ndarray, arr: np.ndarray) -> np.ndarray:
    return np.einsum("i,i...->...", mu, arr)


def period_map(
    ts: TSModel,
    gains: Gains,
    mu: np.ndarray,
    timing: Timing,
    observer: str = "corrected",
) -> PeriodMap:
    """The one-period map of the sampled loop at frozen memberships ``mu``.

    Parameters
    ----------
    ts, gains
        T-S model (the plant and the design model, as in the nominal certificate) and the
        gains of (7), (8).
    mu
        Memberships, shape (h,), held over the period (the engine blends every matrix with
        the same ``mu``).
    timing
        Period and delays.
    observer
        ``"corrected"`` (``G fhat`` in z') or ``"printed"`` (``B fhat``), as in
        :func:`ftc.synthesis.error_system.build_error_system`.

    Returns
    -------
    PeriodMap
        The raw map and its blocks in the error coordinates (module docstring).

    Raises
    ------
    FTCError
        When the gains do not fit the T-S model.
    """
    check_inputs(ts, gains, observer, "model")
    mu = np.asarray(mu, dtype=float)
    lay = layout(ts, gains, timing)
    m, p = lay.m, lay.p
    C, T2, Ts = gains.C, gains.T2, timing.period
    A, B, R = _blend(mu, ts.A), _blend(mu, ts.B), _blend(mu, ts.R)
    KP, KI, KD, Kf = (_blend(mu, g) for g in (gains.KP, gains.KI, gains.KD, gains.Kf))
    N, L, G = _blend(mu, gains.N), _blend(mu, gains.L), _blend(mu, gains.G)
    F = G if observer == "corrected" else B
    GPhi = gains.Gamma @ _blend(mu, gains.Phi)
    sl = lay.raw_slices()
    ns, nw = lay.raw_size, lay.w_size
    Z = np.eye(ns + nw)  # rows over X = (S, w)
    x, xr, z, q, xI = (Z[sl[k]] for k in ("x", "x_r", "z", "q", "x_I"))
    ubuf = Z[sl["ubuf"]].reshape(lay.lu, p, ns + nw)
    wbuf = Z[sl["wbuf"]].reshape(lay.lw, m, ns + nw)
    u, f, d = Z[ns : ns + 1], Z[ns + 1 : ns + 1 + p], Z[ns + 1 + p :]

    # the controller at t_k: the measurement it reads
    (D_y, r_y), (D_u, r_u) = lay.d_y, lay.d_u
    y = (C @ x if D_y == 0 else wbuf[D_y - 1]) if r_y == 0 else wbuf[D_y]
    ICT2 = np.eye(m) - C @ T2
    xhat = z + T2 @ y
    ey = ICT2 @ y - C @ z
    fhat = q + GPhi @ ey
    eyr = C @ xr - y
    rhs = C @ (A @ xr + B @ u - A @ xhat - B @ (fhat + u))  # model-based derivative
    Delta = np.eye(p) + KD @ C @ B
    v = np.linalg.solve(Delta, KP @ eyr + KI @ xI - Kf @ fhat + KD @ rhs)
    u_c = u + v

    # the plant over [t_k, t_k + Ts): command u_c[k - d_u] (ZOH), fault f, disturbance d
    def command(j: int) -> np.ndarray:  # u_c[k - j]
        return u_c if j == 0 else ubuf[j - 1]

    cuts = {0, timing.steps}
    if r_u:
        cuts.add(r_u)
    if r_y:
        cuts.add(timing.steps - r_y)
    edges = sorted(cuts)
    Bg = np.hstack([B, R])
    xs = x
    sample = C @ x
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        cmd = command(D_u + 1) if (r_u and a < r_u) else command(D_u)
        Phi_s, Gam_s = zoh(A, Bg, (b - a) * timing.dt)
        xs = Phi_s @ xs + Gam_s @ np.vstack([cmd + f, d])
        if r_y and b == timing.steps - r_y:
            sample = C @ xs
    x_new = xs

    # the software [x_r; z; q], one RK4 step of size Ts with y, u, u_c held
    M = software_matrix(A, N, F, GPhi @ C, gains.sigma)
    c = np.vstack(
        [B @ u, G @ u_c + L @ y + F @ GPhi @ ICT2 @ y, gains.sigma * GPhi @ ICT2 @ y]
    )
    if timing.software == "rk4":
        Phi4, Psi4 = rk4_matrices(M, Ts)
    else:
        Phi4, Psi4 = zoh(M, np.eye(M.shape[0]), Ts)
    soft = Phi4 @ np.vstack([xr, z, q]) + Psi4 @ c
    xI_new = xI + Ts * gains.H_int @ eyr

    rows = [x_new, soft, xI_new]
    if lay.lu:
        rows.append(np.vstack([u_c, *ubuf[:-1]]))
    if lay.lw:
        newest = sample if r_y else C @ x
        rows.append(np.vstack([newest, *wbuf[:-1]]))
    full = np.vstack(rows)
    raw, raw_w = full[:, :ns], full[:, ns:]
    return _in_error_coordinates(raw, raw_w, lay, gains, GPhi)


def _in_error_coordinates(
    raw: np.ndarray, raw_w: np.ndarray, lay: Layout, gains: Gains, GPhi: np.ndarray
) -> PeriodMap:
    """Write the raw map in ``(zeta, x_r)`` (module docstring) and split its blocks."""
    n, m, p = lay.n, lay.m, lay.p
    C, T1 = gains.C, gains.T1
    sl = lay.raw_slices()
    ns, nw = lay.raw_size, lay.w_size
    T = np.zeros((ns, ns))
    Tw = np.zeros((ns, nw))
    r = 0

    def put(rows: int) -> slice:
        nonlocal r
        s = slice(r, r + rows)
        r += rows
        return s

    et = put(n)
    T[et, sl["x_r"]], T[et, sl["x"]] = np.eye(n), -np.eye(n)
    xi = put(lay.nI)
    T[xi, sl["x_I"]] = np.eye(lay.nI)
    es = put(n)
    T[es, sl["x"]], T[es, sl["z"]] = T1, -np.eye(n)
    ef = put(p)  # e_f = f - q - Gamma Phi C e_s
    T[ef, sl["q"]] = -np.eye(p)
    T[ef] -= GPhi @ C @ T[es]
    Tw[ef, 1 : 1 + p] = np.eye(p)
    ub = put(p * lay.lu)
    T[ub, sl["ubuf"]] = np.eye(p * lay.lu)
    wb = put(m * lay.lw)  # eps_j = C x_r - m_j
    T[wb, sl["wbuf"]] = -np.eye(m * lay.lw)
    T[wb, sl["x_r"]] = np.tile(C, (lay.lw, 1))
    xr = put(n)
    T[xr, sl["x_r"]] = np.eye(n)
    Ti = np.linalg.inv(T)
    A_full = T @ raw @ Ti
    # zeta+ = T (raw S + raw_w w) + Tw w[k+1], S = Ti (zeta - Tw w)
    Bw = T @ raw_w - A_full @ Tw + Tw
    nz = ns - n
    leak = float(np.abs(A_full[nz:, :nz]).max(initial=0.0))
    if leak > 1e-9 * max(1.0, float(np.abs(A_full).max())):
        raise AssertionError(f"the reference model sees the errors ({leak:.1e}): not triangular")
    return PeriodMap(
        raw=raw,
        raw_w=raw_w,
        A=A_full[:nz, :nz],
        B_xr=A_full[:nz, nz:],
        A_ref=A_full[nz:, nz:],
        Bw=Bw[:nz],
        Bdw=Tw[:nz],
        T=T,
        Tw=Tw,
    )


@dataclass(frozen=True)
class SampledLoop:
    """The one-period maps of the sampled loop over a membership grid.

    Attributes
    ----------
    state_order
        Names of ``zeta``.
    mu
        (V, h) memberships of each map; the first ``h`` rows are the vertices.
    A, B_xr, A_ref, Bw
        Stacked :class:`PeriodMap` blocks, (V, ...).
    timing, observer
        What the maps model.
    """

    state_order: tuple[str, ...]
    mu: np.ndarray
    A: np.ndarray
    B_xr: np.ndarray
    A_ref: np.ndarray
    Bw: np.ndarray
    maps: tuple[PeriodMap, ...]
    timing: Timing
    observer: str

    @property
    def size(self) -> int:
        return self.A.shape[1]

    def spectral_radius(self) -> np.ndarray:
        """Largest eigenvalue modulus of each ``A_v`` (a necessary condition: < 1)."""
        return np.array([np.abs(np.linalg.eigvals(a)).max() for a in self.A])

    def export(self) -> dict[str, object]:
        """JSON payload: state order, memberships, every map's blocks."""
        t = self.timing
        return {
            "kind": "sampled",
            "state_order": list(self.state_order),
            "period": t.period,
            "dt": t.dt,
            "input_delay": t.input_delay,
            "measurement_delay": t.measurement_delay,
            "observer": self.observer,
            "maps": [
                {"mu": mu.tolist(), "A": a.tolist(), "B_xr": b.tolist(), "A_ref": r.tolist()}
                for mu, a, b, r in zip(self.mu, self.A, self.B_xr, self.A_ref, strict=True)
            ],
        }


def membership_points(h: int, points: int) -> np.ndarray:
    """The vertices first, then the rest of :func:`ftc.synthesis.error_system.membership_grid`
    (``points`` <= 1: the vertices only)."""
    eye = np.eye(h)
    if points <= 1:
        return eye
    grid = membership_grid(h, points)
    rest = [g for g in grid if not np.any(np.all(np.isclose(g, eye), axis=1))]
    return np.vstack([eye, *rest]) if rest else eye


def build_sampled_loop(
    ts: TSModel,
    gains: Gains,
    timing: Timing,
    observer: str = "corrected",
    points: int = 11,
) -> SampledLoop:
    """The one-period maps at the vertices and at a membership grid (``points`` per edge
    for two rules; see :func:`membership_points`)."""
    mus = membership_points(ts.n_vertices, points)
    maps = tuple(period_map(ts, gains, mu, timing, observer) for mu in mus)
    lay = layout(ts, gains, timing)
    return SampledLoop(
        state_order=sampled_state_order(lay),
        mu=mus,
        A=np.stack([pm.A for pm in maps]),
        B_xr=np.stack([pm.B_xr for pm in maps]),
        A_ref=np.stack([pm.A_ref for pm in maps]),
        Bw=np.stack([pm.Bw for pm in maps]),
        maps=maps,
        timing=timing,
        observer=observer,
    )
