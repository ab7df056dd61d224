"""The compiled shadow simulation: against scipy's ODE solver, and its on-disk cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from ftc.model.params import Params
from ftc.model.ts import build_ts_model
from ftc.sim.mismatch import Kernels, kernels, shadow_simulation

DT = 1e-3


def held_input_reference(params: Params, x0, u, g, inc) -> np.ndarray:
    """The T-S model (TSModel.vector_field, clipped memberships) integrated by scipy's
    DOP853 step by step with the input and the velocity-row acceleration held over each
    step, then the position-row increment added (the plant's realisation of R d)."""
    model = build_ts_model(params)
    x, out = np.asarray(x0, dtype=float), [np.asarray(x0, dtype=float)]
    for k in range(u.shape[0] - 1):
        acc = np.array([0.0, g[k, 0], 0.0, g[k, 1]])

        def f(_t, y, k=k, acc=acc):
            return model.vector_field(y, u[k]) + acc

        sol = solve_ivp(f, (0.0, DT), x, method="DOP853", rtol=1e-13, atol=1e-15)
        x = sol.y[:, -1].copy()
        x[[0, 2]] += inc[k]
        out.append(x)
    return np.array(out)


def test_compiled_shadow_matches_scipy_ode_with_held_input():
    """A batch of two runs (one starting out of the sector, where the memberships clip) of
    the plant's and of a swapped-parameter model, on the compiled path, equals scipy's
    solution to RK4's accuracy at dt = 1 ms (measured up to 8e-11 on states of up to 12
    rad/s; bound 1e-9)."""
    rng = np.random.default_rng(11)
    T = 150
    x0 = np.array([[0.1, 0.0, 0.3, 0.0], [0.0, 0.5, 2.2, -1.0]])
    u = rng.standard_normal((2, T, 1))
    g = 0.01 * rng.standard_normal((2, T, 2))
    inc = 1e-5 * rng.standard_normal((2, T, 2))
    for params in (Params(), Params().scaled({"m": 1.2, "k": 0.9})):
        assert kernels(params).flexible_joint is not None  # the compiled path
        got = shadow_simulation(params, x0, u, g, inc, DT)
        for b in range(2):
            want = held_input_reference(params, x0[b], u[b], g[b], inc[b])
            assert np.abs(got[b] - want).max() < 1e-9


SHADOW = textwrap.dedent(
    """
    import json
    import numpy as np
    from ftc.model.params import Params
    from ftc.sim.mismatch import _shadow_flexible_joint, shadow_simulation

    rng = np.random.default_rng(5)
    u, g, inc = rng.standard_normal((50, 1)), np.zeros((50, 2)), np.zeros((50, 2))
    x = shadow_simulation(Params(), np.array([0.0, 0.0, 0.4, 0.0]), u, g, inc, 1e-3)
    stats = _shadow_flexible_joint.dispatcher().stats
    print(json.dumps({"cached": _shadow_flexible_joint.cached, "x": x.tolist(),
                      "hits": sum(stats.cache_hits.values()),
                      "misses": sum(stats.cache_misses.values())}))
    """
)


def shadow_in_subprocess(env: dict[str, str]) -> dict:
    full = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    full.update(env)
    proc = subprocess.run(
        [sys.executable, "-c", SHADOW], capture_output=True, text=True, env=full, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_kernel_is_cached_in_the_per_user_cache_and_reused(tmp_path: Path):
    """With NUMBA_CACHE_DIR unset the cache goes to $XDG_CACHE_HOME/ftc/numba: the first
    process compiles and writes it, the second loads it (numba's own hit/miss counts)."""
    env = {"XDG_CACHE_HOME": str(tmp_path)}
    first = shadow_in_subprocess(env)
    assert first["cached"] is True and first["misses"] == 1 and first["hits"] == 0
    assert list((tmp_path / "ftc" / "numba").rglob("*.nbi"))  # numba's cache index
    second = shadow_in_subprocess(env)
    assert second["hits"] == 1 and second["misses"] == 0
    assert second["x"] == first["x"]


def test_no_writable_cache_directory_compiles_without_cache(tmp_path: Path):
    """The cache directory below a regular file (not creatable, even for root) and numba's
    other locations ruled out: the kernel compiles uncached and gives the same numbers."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    env = {"XDG_CACHE_HOME": str(blocker)}
    env["NUMBA_CACHE_LOCATOR_CLASSES"] = "UserProvidedCacheLocator"  # no fallback location
    out = shadow_in_subprocess(env)
    assert out["cached"] is False
    # the general term lists on Python floats: other code, the same arithmetic and bits
    rng = np.random.default_rng(5)
    u = rng.standard_normal((50, 1))
    cols = np.concatenate([u, np.zeros((50, 4))], axis=-1)[:-1].T.tolist()
    general = Kernels(build_ts_model(), specialise=False)
    rows, _ = general.shadow_scalar((0.0, 0.0, 0.4, 0.0), cols, DT)
    assert out["x"] == [list(r) for r in rows]
