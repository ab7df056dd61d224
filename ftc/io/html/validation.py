"""The HTML report of ``ftc validate`` (``report.html`` beside ``report.json``).

Built from the report as written (:func:`ftc.suite.outputs.write_validation`) and the files
it names in the output directory: the verdict table with each criterion's value, threshold
and signed margin (:func:`ftc.io.html.margins.criterion_margins`), the runs' settings,
events and metrics, the paper's figures embedded, the table of the gains' design
certificate as their provenance carries it (no LMI is solved again here), the
model-mismatch statistics (docs/recording.md), the recordings with the command that opens
them, and the provenance. See docs/report.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ftc.io.html.common import provenance_section, recording_rows, run_context
from ftc.io.html.margins import criterion_margins
from ftc.io.html.page import esc, fmt, href, image, num, page, table, verdict_badge, write_page

__all__ = ["render_validation", "write_validation_html"]

#: The metrics shown in each run's short table (all of them are in a fold below it).
KEY_METRICS = (
    "track_rms.theta_l",
    "track_max.theta_l",
    "track_growth_rate.theta_l",
    "fault_est_rms_rel",
    "fault_eq_est_rms_rel",
    "effort_rms",
    "effort_max",
    "time_out_of_sector",
)
STATES = ("theta_m", "omega_m", "theta_l", "omega_l")
UNITS = {"theta_m": "rad", "omega_m": "rad/s", "theta_l": "rad", "omega_l": "rad/s"}


def _margin_cells(c: dict[str, Any]) -> list[Any]:
    m, mr = criterion_margins(c)
    rel = fmt(mr) if mr != mr or abs(mr) == float("inf") else f"{100 * mr:+.1f} %"
    absolute = fmt(m) if m != m or abs(m) == float("inf") else f"{m:+.4g}"
    return [(esc(absolute), "num"), (esc(rel), "num")]


def verdict_rows(runs: list[dict[str, Any]]) -> tuple[list[list[Any]], list[str]]:
    """One row per criterion (and per diverged run): run, criterion, value, threshold,
    margin, relative margin, verdict, note."""
    rows, classes = [], []
    for run in runs:
        if run.get("diverged"):
            why = run.get("diverged_cause") or ""
            rows.append([run["name"], f"diverged at t = {fmt(run.get('diverged_at'))} s {why}",
                         "", "", "", "", ("FAIL", "fail"), ""])  # fmt: skip
            classes.append("fail")
        for c in run.get("criteria") or []:
            ok = bool(c.get("passed"))
            rows.append([
                run["name"], (f"<code>{esc(c.get('criterion', ''))}</code>", ""),
                num(c.get("value")), num(c.get("threshold")), *_margin_cells(c),
                ("PASS", "pass") if ok else ("FAIL", "fail"), str(c.get("note") or ""),
            ])  # fmt: skip
            classes.append("pass" if ok else "fail")
        if not run.get("criteria") and not run.get("diverged"):
            rows.append([run["name"], "(no criteria)", "", "", "", "", "", ""])
            classes.append("")
    return rows, classes


def _run_block(i: int, run: dict[str, Any]) -> str:
    st = run.get("settings") or {}
    ctl = st.get("controller") or {}
    gains = run.get("gains") or {}
    rows = [
        ["description", str(run.get("description") or "")],
        ["source", str(run.get("source") or "")],
        ["duration, dt", f"{fmt(st.get('duration'))} s, {fmt(st.get('dt'))} s"],
        ["seed", str(st.get("seed"))],
        ["integrator, outputs", f"{st.get('integrator')}, {st.get('outputs')}"],
        ["gains", f"{gains.get('name', ctl.get('gains'))}"],
        ["controller", f"{'on' if ctl.get('enabled') else 'off'}, observer "
                       f"{ctl.get('observer')}, derivative {ctl.get('derivative')}"],
        ["metrics window", f"t > {fmt(st.get('window_start'))} s"],
    ]  # fmt: skip
    sat = run.get("saturation_certificate")
    if isinstance(sat, dict):  # ftc.suite.saturation_region
        where = "not covered" if not sat.get("covered") else (
            "inside" if sat.get("inside") else "outside")  # fmt: skip
        rows.append(["saturation certificate", f"{where}: {sat.get('reason', '')}"])
    events = run.get("events") or []
    ev = "".join(
        f"<li>t = {esc(fmt(e[0]))} s <b>{esc(e[1])}</b> {esc(e[2])}</li>"
        for e in events
        if isinstance(e, list | tuple) and len(e) >= 3
    )
    metrics = run.get("metrics") or {}
    key = [[k, num(metrics[k])] for k in KEY_METRICS if k in metrics]
    every = [[k, num(v)] for k, v in metrics.items()]
    return (
        f'<article id="run-{i}"><h3>{esc(run["name"])} {verdict_badge(run.get("passed"))}</h3>'
        + table(["setting", "value"], rows)
        + (f"<p>Events:</p><ul>{ev}</ul>" if ev else "")
        + table(["metric", "value"], key, cls="key-metrics")
        + f"<details><summary>all {len(every)} metrics</summary>"
        + table(["metric", "value"], every)
        + "</details></article>"
    )


def figures_section(out: Path, report: dict[str, Any]) -> str:
    """The figures named in the report, embedded (missing files are said so)."""
    names = report.get("figures") or []
    if not names:
        return '<p class="muted">No figures in this run (they are drawn for a run named '
        "<code>c_fault_ftc_design</code>; <code>--no-figures</code> skips them).</p>"
    parts = []
    for name in names:
        p = out / name
        if p.is_file():
            parts.append(image(p, alt=name, caption=name))
        else:
            parts.append(f'<p class="fail">{esc(name)}: missing</p>')
    return "".join(parts)


def _decay(v: Any) -> str:
    if isinstance(v, dict):
        return ", ".join(f"{k} {fmt(x)} 1/s" for k, x in v.items())
    return "-" if v is None else f"{fmt(v)} 1/s"


def certificate_section(runs: list[dict[str, Any]]) -> str:
    """One table per distinct gains set: the design's (or a gains file's) certificate and
    status as its provenance carries it."""
    seen: dict[str, dict[str, Any]] = {}
    used: dict[str, list[str]] = {}
    for run in runs:
        g = run.get("gains") or {}
        name = str(g.get("name", "?"))
        seen.setdefault(name, g.get("provenance") or {})
        used.setdefault(name, []).append(run["name"])
    parts = []
    for name, prov in seen.items():
        cert = prov.get("certificate") if isinstance(prov.get("certificate"), dict) else {}
        rows: list[Any] = [["used by", ", ".join(used[name])],
                           ["method", str(prov.get("method", "-"))]]  # fmt: skip
        if cert:
            rows += [
                ["certified", (verdict_badge(bool(cert.get("certified"))), "")],
                ["decay rate, whole loop", _decay(cert.get("decay_rate"))],
                ["decay rate, tracking (e_t, x_I)", _decay(cert.get("tracking_decay"))],
                ["decay rate, estimation (e_s, e_f)", _decay(cert.get("estimation_decay"))],
                ["slowest vertex eigenvalue", f"{fmt(cert.get('slowest_eigenvalue'))} 1/s at "
                 f"vertex {cert.get('slowest_vertex')}"],
                ["representation residual", fmt(cert.get("representation_residual"))],
                ["kappa (bound on cond P)", fmt(cert.get("kappa"))],
                ["verdict", str(cert.get("reason", ""))],
            ]  # fmt: skip
        if "design_decay" in prov:
            rows.append(["design decay rates", _decay(prov["design_decay"])])
        if "lmi_max_eig" in prov:
            lm = prov["lmi_max_eig"]
            rows.append(["largest LMI eigenvalue (numpy re-check, < 0)",
                         ", ".join(f"{k} {fmt(v)}" for k, v in lm.items())
                         if isinstance(lm, dict) else fmt(lm)])  # fmt: skip
        if "status" in prov:
            stt = prov["status"]
            rows.append(["solver status", ", ".join(f"{k}: {v}" for k, v in stt.items())
                         if isinstance(stt, dict) else str(stt)])  # fmt: skip
        if "solver" in prov:
            rows.append(["solver", str(prov["solver"])])
        if "max_abs_gain" in prov and isinstance(prov["max_abs_gain"], dict):
            rows.append(
                [
                    "largest |gain|",
                    ", ".join(f"{k} {fmt(v)}" for k, v in prov["max_abs_gain"].items()),
                ]
            )
        if "source" in prov:
            rows.append(["source", str(prov["source"])])
        if not cert:
            rows.append(["certificate", "not carried by these gains: "
                         "ftc certify GAINS computes it (docs/design.md)"])  # fmt: skip
        parts.append(f"<h3>gains: {esc(name)}</h3>" + table(["", ""], rows, cls="certificate"))
    return "".join(parts)


def mismatch_section(runs: list[dict[str, Any]]) -> str:
    """Per run and model (the true plant's T-S model, the design model): the shadow
    model's and the one-step residual's RMS and maximum per state, and the time out of
    the sector (docs/recording.md)."""
    rows = []
    for run in runs:
        mm = run.get("mismatch") or {}
        for model in ("model", "design"):
            m = mm.get(model)
            if not isinstance(m, dict):
                continue
            for stat in ("shadow", "residual", "residual_in_sector"):
                s = m.get(stat)
                if not isinstance(s, dict):
                    continue
                for agg in ("rms", "max"):
                    vals = s.get(agg) or {}
                    rows.append([run["name"], model, f"{stat} {agg}",
                                 *(num(vals.get(x), 3) for x in STATES)])  # fmt: skip
    sector = [
        [run["name"], num((run.get("mismatch") or {}).get("sector", {}).get("time_out_s")),
         num((run.get("mismatch") or {}).get("sector", {}).get("fraction_out")),
         num((run.get("mismatch") or {}).get("sector", {}).get("n_exits"))]
        for run in runs if isinstance((run.get("mismatch") or {}).get("sector"), dict)
    ]  # fmt: skip
    if not rows and not sector:
        return '<p class="muted">No mismatch statistics in this report.</p>'
    return (
        "<p>The T-S model run beside the plant (shadow: its open-loop state against the "
        "plant's; residual: one step of the model from the plant's state); values near "
        "1e-16 are round-off: the model is exact there.</p>"
        + table(
            ["run", "model", "statistic", *(f"{s} [{UNITS[s]}]" for s in STATES)],
            rows,
            cls="mismatch",
        )
        + "<h3>Sector</h3>"
        + table(["run", "time out of sector [s]", "fraction", "exits"], sector)
    )


def recordings_section(out: Path, report: dict[str, Any]) -> str:
    """Every file a run lists (recordings first), linked; each ``.rrd`` with its command."""
    viewer = str(report.get("viewer") or "rerun-sdk")
    rec, other = [], []
    for run in report.get("runs") or []:
        for kind, rel in (run.get("files") or {}).items():
            if not isinstance(rel, str):
                continue
            if rel.endswith(".rrd"):
                rec.append(recording_rows(out, f"{run['name']} ({kind})", rel, viewer))
            else:
                link = (f'<a href="{href(rel)}">{esc(rel)}</a>', "")
                other.append([run["name"], kind, link])
    body = (
        table(["run", "recording", "size", "open with"], rec, cls="recordings")
        if rec
        else '<p class="muted">No recordings in this run (<code>--no-recordings</code>).</p>'
    )
    if other:
        body += "<h3>Tables</h3>" + table(["run", "kind", "file"], other)
    return body + (
        '<p class="muted">Links are relative: keep this page beside the run\'s files. '
        "Without a display, <code>ftc inspect FILE.rrd</code> lists what a recording holds."
        "</p>"
    )


def render_validation(
    out: Path, report: dict[str, Any], context: dict[str, Any] | None = None
) -> str:
    """The page of a validation report (``out``: the directory its files are in)."""
    context = run_context() if context is None else context
    runs = report.get("runs") or []
    crit = [c for r in runs for c in r.get("criteria") or []]
    failed = sum(1 for c in crit if not c.get("passed")) + sum(1 for r in runs if r.get("diverged"))
    passed = bool(report.get("passed"))
    header = (
        f"<h1>ftc validate {verdict_badge(passed)}</h1>"
        f'<p class="muted">{len(runs)} run(s), {len(crit)} criteria, {failed} failed; '
        f"{esc(report.get('tool', 'ftc'))}, {esc(report.get('created', ''))}</p>"
    )
    rows, classes = verdict_rows(runs)
    verdicts = table(
        ["run", "criterion", "value", "threshold", "margin", "margin (rel.)", "verdict", "note"],
        rows,
        cls="verdicts",
        row_classes=classes,
    ) + (
        '<p class="muted">Margin: signed distance to the threshold, positive when the '
        "criterion passes; relative: over |threshold|.</p>"
    )
    seeds = ", ".join(f"{r['name']}: {(r.get('settings') or {}).get('seed')}" for r in runs)
    extra = [["wall time", f"{fmt(report.get('wall_time_s'))} s"], ["seeds", seeds],
             ["viewer", (f"<code>{esc(report.get('viewer', '?'))}</code>", "")]]  # fmt: skip
    sections = [
        ("verdicts", "Verdicts", verdicts),
        ("runs", "Runs", "".join(_run_block(i, r) for i, r in enumerate(runs))),
        ("figures", "Figures", figures_section(out, report)),
        ("certificate", "Certificate", certificate_section(runs)),
        ("mismatch", "Model mismatch", mismatch_section(runs)),
        ("recordings", "Recordings", recordings_section(out, report)),
        ("provenance", "Provenance", provenance_section(report, context, extra)),
    ]
    title = f"ftc validate: {'PASS' if passed else 'FAIL'}"
    return page(title, header, sections)


def write_validation_html(
    out: Path, report: dict[str, Any], context: dict[str, Any] | None = None
) -> Path:
    """Write ``out/report.html`` atomically; returns its path."""
    return write_page(out / "report.html", render_validation(out, report, context))
