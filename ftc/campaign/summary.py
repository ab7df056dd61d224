"""Campaign summary: pass rates, metric statistics, sensitivity, worst cases and plots.

Everything is computed from the stored rows (``results.jsonl``), so a summary can be
rebuilt at any time from an output directory. The rows are read once into a few float
columns (the perturbed factors and the summary metrics, 8 bytes each per run); no
trajectory is held.

Sensitivity of a metric to a parameter, per gains set, over the runs that completed:

* ``pearson`` and ``spearman`` correlation of the metric with the parameter;
* ``slope``: least-squares slope d(metric)/d(x), x the factor (relative parameters) or the
  value (absolute ones); ``slope_10pct`` = slope x 0.1 for factors: the metric change per
  10 % change of the parameter;
* ``src``: standardised regression coefficient from one multiple linear regression of the
  metric on all perturbed parameters (the parameters are drawn independently, so SRC^2 is
  roughly the share of the metric's variance the parameter explains, linearly);
* ``spearman_dev``: Spearman correlation with the distance from the nominal value
  (``|factor - 1|``, or ``|value - base value|``), positive when the metric worsens on both
  sides of nominal, which a correlation with the parameter itself does not show;
* ``eta2``: the correlation ratio Var(E[metric | parameter]) / Var(metric) over quantile
  bins (bias-adjusted), a first-order sensitivity index that sees any shape of dependence.

Margins: every criterion's entry of the pass rates names its smallest signed margin
(:func:`ftc.config.criteria.margin`) over the runs and the sample that holds it; a run
that diverged or raised has the margin ``-inf`` and so holds it first.

Verdicts (:mod:`ftc.campaign.statistics`): every pass rate (per gains set and per criterion)
comes with its exact 95 % Clopper-Pearson interval, a ``required_pass_rate`` is met when the
interval's lower bound reaches it, and every summary metric has its CVaR, the mean of its
worst 10 % of the runs (:func:`metric_cvar`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.campaign.statistics import (
    CONFIDENCE,
    WORST_FRACTION,
    attainable,
    clopper_pearson,
    cvar,
    meets,
    tail_size,
)
from ftc.campaign.store import iter_rows
from ftc.config.campaign import Campaign
from ftc.control.gains import Gains
from ftc.files.atomic import atomic_write, check_png
from ftc.files.names import safe_join
from ftc.io.report import margins_of, write_report
from ftc.progress import RunProgress


def _nan(v: Any) -> float:
    return math.nan if v is None else float(v)


def load_columns(camp: Campaign, out: Path) -> dict[str, dict[str, Any]]:
    """Per gains label: arrays of units, samples, factors, metrics, verdicts."""
    metrics = list(dict.fromkeys([*camp.summary_metrics, camp.record.metric]))
    names = [p.name for p in camp.parameters]
    crit_desc: list[str] = []
    cols: dict[str, dict[str, list]] = {
        g.label: {
            "unit": [],
            "sample": [],
            "family": [],
            "passed": [],
            "diverged": [],
            "diverged_at": [],
            "error": [],
            "crit": [],
            "margin": [],
            **{f"x.{n}": [] for n in names},
            **{f"m.{m}": [] for m in metrics},
        }
        for g in camp.gains
    }
    for row in iter_rows(out):
        c = cols.get(row["gains"])
        if c is None:
            continue
        c["unit"].append(row["unit"])
        c["sample"].append(row["sample"])
        c["family"].append(row.get("family"))
        c["passed"].append(bool(row["passed"]))
        c["diverged"].append(bool(row["diverged"]))
        c["diverged_at"].append(_nan(row["diverged_at"]))
        c["error"].append(row.get("error"))
        crit = row.get("criteria") or []
        if not crit_desc and crit:
            crit_desc = [x["criterion"] for x in crit]
        c["crit"].append([bool(x["passed"]) for x in crit])
        c["margin"].append([margins_of(x) for x in crit])
        for n in names:
            p = next(p for p in camp.parameters if p.name == n)
            key = "factors" if p.relative else "plant"
            c[f"x.{n}"].append(_nan((row.get(key) or {}).get(n)))
        for m in metrics:
            c[f"m.{m}"].append(_nan((row.get("metrics") or {}).get(m)))
    res: dict[str, dict[str, Any]] = {}
    for label, c in cols.items():
        d: dict[str, Any] = {
            k: np.asarray(v, dtype=float)
            for k, v in c.items()
            if k.startswith(("x.", "m.")) or k == "diverged_at"
        }
        d["unit"] = np.asarray(c["unit"], dtype=int)
        d["sample"] = np.asarray(c["sample"], dtype=int)
        d["passed"] = np.asarray(c["passed"], dtype=bool)
        d["diverged"] = np.asarray(c["diverged"], dtype=bool)
        d["error"] = c["error"]
        d["family"] = c["family"]
        d["crit"] = np.asarray(c["crit"], dtype=bool).reshape(len(c["unit"]), -1)
        d["margin"] = np.asarray(c["margin"], dtype=float).reshape(
            len(c["unit"]), len(crit_desc), 2
        )
        d["crit_desc"] = crit_desc
        res[label] = d
    return res


def _stats(v: np.ndarray) -> dict[str, Any]:
    f = v[np.isfinite(v)]
    if f.size == 0:
        return {"n": 0, "nan": int(v.size)}
    q = np.percentile(f, [5, 50, 95])
    return {
        "n": int(f.size),
        "nan": int(v.size - f.size),
        "mean": float(f.mean()),
        "std": float(f.std()),
        "min": float(f.min()),
        "p05": float(q[0]),
        "p50": float(q[1]),
        "p95": float(q[2]),
        "max": float(f.max()),
    }


def higher_is_worse(camp: Campaign, metric: str) -> bool:
    """Direction of a metric for its CVaR: that of its first criterion (``max``: higher is
    worse, ``min``: lower is worse); a metric without a criterion is taken as a cost
    (higher is worse, the upper tail), except ``decay_rate`` (lower is worse)."""
    for c in camp.criteria:
        if c.metric == metric:
            return c.op == "max"
    return metric != "decay_rate"  # a measured decay rate: slower (lower) is worse


def metric_cvar(c: dict[str, Any], metric: str, higher: bool) -> dict[str, Any]:
    """The CVaR entry of one metric of one gains set's columns (:func:`load_columns`).

    The runs counted are those that diverged or failed (an error row), each the worst case
    (:func:`ftc.campaign.statistics.cvar`: the tail mean is then infinite, written as
    null), and those that completed with a value; a completed run without one (a metric
    undefined there, ``fault_est_rms_rel`` without a fault) is not counted.
    """
    v = np.array(c[f"m.{metric}"], dtype=float)
    bad = c["diverged"] | np.array([e is not None for e in c["error"]], dtype=bool)
    v[bad] = math.nan
    v = v[bad | ~np.isnan(c[f"m.{metric}"])]
    k = tail_size(v.size, WORST_FRACTION)
    return {
        "value": cvar(v, WORST_FRACTION, higher) if v.size else math.nan,
        "worse": "higher" if higher else "lower",
        "runs": int(v.size),
        "tail": k,
        "diverged": int(np.isnan(v).sum()),
    }


def required_notes(camp: Campaign) -> list[str]:
    """A warning per ``required_pass_rate`` the campaign's runs cannot demonstrate: above the
    lower bound of all of them passing (:func:`ftc.campaign.statistics.attainable`), so the
    requirement fails whatever the runs do (``1.0`` always; ``0.9`` on fewer than 36 runs)."""
    n = camp.n_samples
    top = attainable(n, CONFIDENCE)
    return [
        f"warning: campaign {camp.name}: required_pass_rate.{label} = {100 * req:g} % cannot "
        f"be met on {n} runs (judged on the lower bound of the {100 * CONFIDENCE:g} % interval; "
        f"{n} of {n} passing give {100 * top:.1f} %)"
        for label, req in camp.required_pass_rate.items()
        if req > top
    ]


def _rate(k: int, n: int) -> dict[str, Any]:
    lo, hi = clopper_pearson(k, n, CONFIDENCE)
    return {"rate": k / n if n else math.nan, "lower": lo, "upper": hi}


def smallest_margin(c: dict[str, Any], i: int) -> dict[str, Any] | None:
    """The smallest signed margin of criterion ``i`` over one gains set's runs
    (:func:`load_columns`) and where it is: ``{"margin", "margin_rel", "passed", "sample",
    "unit"}`` (the lowest unit on a tie), or None when no run has a margin (no runs, or
    rows of an older ftc without margins)."""
    m = c["margin"][:, i, 0]
    ok = ~np.isnan(m)
    if not ok.any():
        return None
    j = int(np.flatnonzero(ok)[np.lexsort((c["unit"][ok], m[ok]))[0]])
    return {
        "margin": float(m[j]),
        "margin_rel": float(c["margin"][j, i, 1]),
        "passed": bool(c["crit"][j, i]),
        "sample": int(c["sample"][j]),
        "unit": int(c["unit"][j]),
    }


def _rank(v: np.ndarray) -> np.ndarray:
    from scipy.stats import rankdata

    return rankdata(v)


def correlation_ratio(x: np.ndarray, y: np.ndarray) -> float | None:
    """First-order sensitivity index of y to x, estimated by binning: the correlation ratio
    eta^2 = Var(E[y | x]) / Var(y) over quantile bins of x (unique values for a grid),
    adjusted for the bias of binning noise, ``1 - (1 - eta^2) (n - 1) / (n - bins)``, clipped
    at 0. Unlike a correlation it sees a V-shaped dependence (worse on both sides of the
    nominal value)."""
    n = x.size
    uniq = np.unique(x)
    if uniq.size <= 10:
        labels = np.searchsorted(uniq, x)
        nb = uniq.size
    else:
        nb = int(max(2, min(10, n // 10)))
        edges = np.quantile(x, np.linspace(0, 1, nb + 1)[1:-1])
        labels = np.searchsorted(edges, x, side="right")
    if nb < 2 or n <= nb:
        return None
    total = float(((y - y.mean()) ** 2).sum())
    if total <= 0:
        return None
    between = sum(
        (labels == b).sum() * (y[labels == b].mean() - y.mean()) ** 2
        for b in range(nb)
        if (labels == b).any()
    )
    eta2 = between / total
    return float(max(0.0, 1.0 - (1.0 - eta2) * (n - 1) / (n - nb)))


def sensitivity(
    x: dict[str, np.ndarray], y: np.ndarray, nominal: dict[str, float] | None = None
) -> dict[str, dict[str, Any]]:
    """Correlations, slopes, standardised regression coefficients and correlation ratios
    of y on each x; ``spearman_dev``: Spearman correlation of y with ``|x - nominal|``."""
    names = list(x)
    nominal = nominal or {}
    ok = np.isfinite(y)
    for n in names:
        ok &= np.isfinite(x[n])
    out: dict[str, dict[str, Any]] = {}
    n_ok = int(ok.sum())
    yy = y[ok]
    src: dict[str, float] = {}
    varying = [n for n in names if n_ok >= 3 and np.ptp(x[n][ok]) > 0]
    if varying and n_ok > len(varying) + 1 and yy.std() > 0:
        X = np.column_stack([(x[n][ok] - x[n][ok].mean()) / x[n][ok].std() for n in varying])
        A = np.column_stack([np.ones(n_ok), X])
        coef, *_ = np.linalg.lstsq(A, (yy - yy.mean()) / yy.std(), rcond=None)
        src = {n: float(c) for n, c in zip(varying, coef[1:], strict=True)}
    for n in names:
        entry: dict[str, Any] = {
            "n": n_ok, "pearson": None, "spearman": None, "slope": None, "src": src.get(n),
            "spearman_dev": None, "eta2": None,
        }  # fmt: skip
        if n in varying and yy.std() > 0:
            xx = x[n][ok]
            entry["pearson"] = float(np.corrcoef(xx, yy)[0, 1])
            entry["spearman"] = float(np.corrcoef(_rank(xx), _rank(yy))[0, 1])
            entry["slope"] = float(np.polyfit(xx, yy, 1)[0])
            if n in nominal:
                dev = np.abs(xx - nominal[n])
                if np.ptp(dev) > 0:
                    entry["spearman_dev"] = float(np.corrcoef(_rank(dev), _rank(yy))[0, 1])
            entry["eta2"] = correlation_ratio(xx, yy)
        out[n] = entry
    return out


def worst_units(c: dict[str, Any], metric: str, k: int) -> list[int]:
    """Indices of the k worst runs: errors and diverged runs first (earliest first), then by
    the metric, highest first."""
    v = c[f"m.{metric}"]
    bad = np.array([e is not None for e in c["error"]], dtype=bool) | c["diverged"]
    t_div = np.where(np.isnan(c["diverged_at"]), math.inf, c["diverged_at"])
    key = np.where(bad, -math.inf, np.where(np.isnan(v), math.inf, -v))
    order = np.lexsort((c["unit"], np.where(bad, t_div, 0.0), key))
    return [int(i) for i in order[:k]]


def _family_rate(c: dict[str, Any], family: str) -> dict[str, Any]:
    """Pass rate (with its interval) and divergences of one gains set's runs of a family."""
    sel = np.array([f == family for f in c["family"]], dtype=bool)
    n, npass = int(sel.sum()), int(c["passed"][sel].sum()) if sel.any() else 0
    crit = c["crit"][sel] if sel.any() else np.zeros((0, len(c["crit_desc"])), dtype=bool)
    return {"runs": n, "passed": npass, **_rate(npass, n),
            "diverged": int(c["diverged"][sel].sum()) if sel.any() else 0,
            "criteria": [{"criterion": d, "passed": int(crit[:, i].sum()),
                          **_rate(int(crit[:, i].sum()), n)}
                         for i, d in enumerate(c["crit_desc"])]}  # fmt: skip


def build_summary(camp: Campaign, out: Path) -> tuple[dict[str, Any], dict[str, dict]]:
    """The JSON summary (without recordings) and the columns it was built from."""
    cols = load_columns(camp, out)
    metric = camp.record.metric
    pass_rate, stats, sens, worst = {}, {}, {}, {}
    for g in camp.gains:
        c = cols[g.label]
        n = int(c["unit"].size)
        npass = int(c["passed"].sum())
        req = camp.required_pass_rate.get(g.label)
        pass_rate[g.label] = {
            "runs": n,
            "passed": npass,
            **_rate(npass, n),
            "diverged": int(c["diverged"].sum()),
            "errors": int(sum(e is not None for e in c["error"])),
            "criteria": [
                {
                    "criterion": d,
                    "passed": int(c["crit"][:, i].sum()),
                    **_rate(int(c["crit"][:, i].sum()), n),
                    "smallest_margin": smallest_margin(c, i),
                }
                for i, d in enumerate(c["crit_desc"])
            ],
            "required": req,
            "met": None if req is None else meets(npass, n, req, CONFIDENCE),
            "attainable": attainable(n, CONFIDENCE),
        }
        stats[g.label] = {
            m: {**_stats(c[f"m.{m}"]), "cvar": metric_cvar(c, m, higher_is_worse(camp, m))}
            for m in camp.summary_metrics
        }
        x = {p.name: c[f"x.{p.name}"] for p in camp.parameters}
        nominal = {p.name: 1.0 if p.relative else getattr(camp.base.params, p.name)
                   for p in camp.parameters}  # fmt: skip
        sens[g.label] = (
            {m: sensitivity(x, c[f"m.{m}"], nominal) for m in camp.summary_metrics} if x else {}
        )
        worst[g.label] = [
            {
                "unit": int(c["unit"][i]),
                "sample": int(c["sample"][i]),
                "value": float(c[f"m.{metric}"][i]),
                "diverged": bool(c["diverged"][i]),
                "diverged_at": float(c["diverged_at"][i]),
                "error": c["error"][i],
                "x": {p.name: float(c[f"x.{p.name}"][i]) for p in camp.parameters},
            }
            for i in worst_units(c, metric, camp.record.worst)
        ]
    by_family = {
        g.label: {
            f.name: _family_rate(cols[g.label], f.name) for f in camp.fault_families
        }
        for g in camp.gains
    }
    summary = {
        "campaign": camp.name,
        "description": camp.description,
        "source": camp.source,
        "samples": camp.n_samples,
        "gains": [g.label for g in camp.gains],
        "units": camp.n_units,
        "runs": int(sum(c["unit"].size for c in cols.values())),
        "parameters": [p.to_json() for p in camp.parameters],
        "verdict": {
            "interval": "clopper-pearson",
            "confidence": CONFIDENCE,
            "required_on": "lower",
            "cvar_worst_fraction": WORST_FRACTION,
        },
        "pass_rate": pass_rate,
        "passed": all(v["met"] is not False for v in pass_rate.values()),
        "pass_rate_by_family": by_family if camp.fault_families else {},
        "metrics": stats,
        "sensitivity": {
            "x": {p.name: "factor" if p.relative else "value" for p in camp.parameters},
            **sens,
        },
        "worst": {"metric": metric, "order": "errors and diverged first, then highest", **worst},
    }
    return summary, cols


def plot_sensitivity(camp: Campaign, cols: dict[str, dict], out: Path) -> list[str]:
    """One PNG per summary metric: the metric against every perturbed parameter."""
    if not camp.parameters:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    files = []
    params = camp.parameters
    ncol = min(4, len(params))
    nrow = -(-len(params) // ncol)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for m in camp.summary_metrics:
        fig, axes = plt.subplots(
            nrow, ncol, figsize=(3.2 * ncol, 2.6 * nrow), squeeze=False, constrained_layout=True
        )
        for ax, p in zip(axes.flat, params, strict=False):
            for gi, g in enumerate(camp.gains):
                c = cols[g.label]
                x, y = c[f"x.{p.name}"], c[f"m.{m}"]
                fin = np.isfinite(y)
                col = colors[gi % len(colors)]
                ax.scatter(
                    x[fin & c["passed"]],
                    y[fin & c["passed"]],
                    s=8,
                    color=col,
                    alpha=0.7,
                    label=g.label,
                )
                ax.scatter(
                    x[fin & ~c["passed"]],
                    y[fin & ~c["passed"]],
                    s=14,
                    color=col,
                    marker="x",
                    alpha=0.9,
                )
                if (~fin).any():  # diverged / no value: drawn on the top edge
                    ax.scatter(
                        x[~fin],
                        np.full((~fin).sum(), 1.0),
                        s=18,
                        marker="v",
                        color=col,
                        transform=ax.get_xaxis_transform(),
                        clip_on=False,
                    )
            ax.set_xlabel(f"{p.name} ({'factor' if p.relative else 'value'})")
            ax.set_ylabel(m)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(params) :]:
            ax.set_visible(False)
        axes.flat[0].legend(fontsize=7, title="x failed, v diverged", title_fontsize=6)
        fig.suptitle(f"{camp.name}: {m} against the plant parameters")
        path = safe_join(out, f"sensitivity_{m}.png")
        try:
            atomic_write(path, partial(fig.savefig, format="png", dpi=110), check_png)
        finally:
            plt.close(fig)
        files.append(path.name)
    return files


def record_cases(
    camp: Campaign,
    summary: dict[str, Any],
    out: Path,
    gains: list[Gains],
    log: Callable[[str], None] | None = None,
    group: int = 8,
    progress: Callable[[str, int, float], RunProgress] | None = None,
) -> list[dict[str, Any]]:
    """Re-run the worst cases (and the listed samples) with a recording, ``group`` at a
    time: ``worst/s<sample>_<gains>.rrd`` and ``.parquet`` (trajectory table).

    ``gains`` are the campaign's resolved gains sets (one per ``camp.gains``). The runs go
    through the validation suite's own path (:func:`ftc.suite.validate.run_suite` and
    :func:`ftc.suite.outputs.write_run_files`), so a recording of a campaign case holds
    exactly what ``ftc validate`` would write for the same scenario. ``progress`` makes
    the progress display of the re-runs (see :func:`ftc.campaign.run.run_campaign`).
    """
    from ftc.suite.outputs import write_run_files
    from ftc.suite.validate import run_suite

    units: dict[int, str] = {}
    for g in camp.gains:
        for w in summary["worst"].get(g.label, []):
            units.setdefault(w["unit"], "worst")
    for s in camp.record.samples:
        for gi in range(len(camp.gains)):
            units.setdefault(s * len(camp.gains) + gi, "listed")
    recorded = []
    todo = sorted(units)
    per_run = camp.base.steps * camp.base.dt
    shown = None if progress is None else progress("recording", len(todo), len(todo) * per_run)
    for start in range(0, len(todo), group):
        chunk = todo[start : start + group]
        scen = [camp.scenario(u) for u in chunk]
        chunk_gains = [gains[camp.unit(u)[1]] for u in chunk]
        results, series, summaries = run_suite(scen, chunk_gains, progress=shown)
        for u, r, ser, summ in zip(chunk, results, series, summaries, strict=True):
            sample, gi = camp.unit(u)
            label = camp.gains[gi].label
            stem = f"s{sample:05d}_{label}"
            entry: dict[str, Any] = {
                "unit": u,
                "sample": sample,
                "gains": label,
                "why": units[u],
                "metrics": r.metrics,
            }
            info = {"campaign": camp.name, "sample": sample, "gains set": label}
            try:
                files = write_run_files(r, ser, summ, out / "worst", stem, info=info)
                entry["recording"] = f"worst/{files['recording']}"
                entry["trajectory"] = f"worst/{files['trajectory']}"
            except (FTCError, ValueError) as exc:
                entry["recording"] = None
                entry["recording_error"] = " ".join(str(exc).split())
            if log:
                log(f"recorded {stem}")
            recorded.append(entry)
    if shown is not None:
        shown.close()
    return recorded


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    """``summary.json``, written atomically (NaN as null)."""
    write_report(path, summary)
