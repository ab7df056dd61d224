"""The HTML report of a campaign (``report.html`` beside ``summary.json``).

Built from the summary as written (:func:`ftc.campaign.summary.build_summary`, completed
by :func:`ftc.campaign.run.run_campaign`) and the files it names: per gains set the pass
rate with its exact Clopper-Pearson interval and the required rate judged on its lower
bound, the same per criterion, the metric statistics with their CVaR, the sensitivity
plots embedded and the sensitivity indices, the worst cases with their parameters and
links to their recordings, the parameters drawn, and the provenance (versions from the
campaign's manifest ``campaign.json``). See docs/report.md.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ftc.io.html.common import provenance_section, recording_rows, run_context
from ftc.io.html.margins import criterion_margins
from ftc.io.html.page import esc, fmt, href, image, num, page, table, verdict_badge, write_page
from ftc.provenance import stamp, viewer_requirement

__all__ = ["render_campaign", "write_campaign_html"]


def _pct(v: Any) -> str:
    return "nan" if v is None else f"{100 * float(v):.1f} %"


def _interval(d: dict[str, Any]) -> tuple[str, str]:
    return esc(f"{_pct(d.get('lower'))} - {_pct(d.get('upper'))}"), "num"


def pass_rate_section(s: dict[str, Any]) -> str:
    """Pass rates per gains set and per criterion with their intervals."""
    conf = 100 * float((s.get("verdict") or {}).get("confidence", 0.95))
    rows, classes = [], []
    for label, pr in (s.get("pass_rate") or {}).items():
        req = pr.get("required")
        met = pr.get("met")
        rows.append([
            label, "all criteria", num(pr.get("runs")), num(pr.get("passed")),
            (esc(_pct(pr.get("rate"))), "num"), _interval(pr), num(pr.get("diverged")),
            num(pr.get("errors")), "-" if req is None else f">= {_pct(req)}",
            ("-", "") if met is None else (("met", "pass") if met else ("NOT met", "fail")),
        ])  # fmt: skip
        classes.append("fail" if met is False else "")
        for cr in pr.get("criteria") or []:
            rows.append([
                label, (f"<code>{esc(cr.get('criterion', ''))}</code>", ""), num(pr.get("runs")),
                num(cr.get("passed")), (esc(_pct(cr.get("rate"))), "num"), _interval(cr),
                "", "", "", "",
            ])  # fmt: skip
            classes.append("")
    head = ["gains", "criterion", "runs", "passed", "rate", f"{conf:g} % interval",
            "diverged", "errors", "required (on the lower bound)", "verdict"]  # fmt: skip
    body = table(head, rows, cls="pass-rates", row_classes=classes)
    body += (
        f'<p class="muted">Exact (Clopper-Pearson) {conf:g} % intervals; a required pass rate '
        "is met when the interval's lower bound reaches it.</p>"
    )
    margins = []
    for label, pr in (s.get("pass_rate") or {}).items():
        for cr in pr.get("criteria") or []:
            sm = cr.get("smallest_margin")
            if isinstance(sm, dict):
                m, mr = criterion_margins(sm)
                margins.append([label, str(cr.get("criterion", "")), num(m),
                                (esc(fmt(100 * mr, 3) + " %"), "num"),
                                str(sm.get("sample", ""))])  # fmt: skip
    if margins:
        body += "<h3>Smallest margins</h3>" + table(
            ["gains", "criterion", "margin", "margin (rel.)", "sample"], margins
        )
    return body


def metrics_section(s: dict[str, Any]) -> str:
    """Per gains set and summary metric: the distribution and the CVaR."""
    frac = 100 * float((s.get("verdict") or {}).get("cvar_worst_fraction", 0.1))
    rows = []
    for label, ms in (s.get("metrics") or {}).items():
        for m, st in ms.items():
            cv = st.get("cvar") or {}
            if cv.get("diverged"):
                cvs = f"{'-' if cv.get('worse') == 'lower' else ''}inf ({cv['diverged']} diverged)"
            else:
                cvs = fmt(cv.get("value"))
            rows.append([m, label, num(st.get("n")), num(st.get("mean")), num(st.get("p05")),
                         num(st.get("p50")), num(st.get("p95")), num(st.get("max")),
                         (esc(cvs), "num"), f"{cv.get('worse', '')} is worse"])  # fmt: skip
    return table(
        ["metric", "gains", "n", "mean", "p05", "median", "p95", "max",
         f"CVaR (worst {frac:g} %)", ""],
        rows,
    )  # fmt: skip


def sensitivity_section(out: Path, s: dict[str, Any]) -> str:
    """The sensitivity plots, embedded, then the indices per metric and parameter."""
    parts = []
    for rel in s.get("plots") or []:
        p = out / rel
        if p.is_file():
            parts.append(image(p, alt=rel, caption=rel))
        else:
            parts.append(f'<p class="fail">{esc(rel)}: missing</p>')
    if not parts:
        parts.append('<p class="muted">No plots (<code>--no-plots</code>, or no parameter '
                     "perturbed).</p>")  # fmt: skip
    sens = s.get("sensitivity") or {}
    rows = []
    for label in s.get("gains") or []:
        for m, by_param in (sens.get(label) or {}).items():
            for p, e in by_param.items():
                rows.append([m, label, p, num(e.get("spearman"), 3), num(e.get("src"), 3),
                             num(e.get("eta2"), 3), num(e.get("spearman_dev"), 3),
                             num(e.get("slope"), 3)])  # fmt: skip
    if rows:
        parts.append(
            "<details><summary>sensitivity indices</summary>"
            + table(
                [
                    "metric",
                    "gains",
                    "parameter",
                    "Spearman",
                    "SRC",
                    "eta^2",
                    "Spearman of |x - nominal|",
                    "slope",
                ],
                rows,
            )  # fmt: skip
            + "</details>"
        )
    return "".join(parts)


def worst_section(out: Path, s: dict[str, Any]) -> str:
    """The worst runs per gains set, their parameters, and links to their recordings."""
    worst = s.get("worst") or {}
    metric = str(worst.get("metric", ""))
    recorded = {(r.get("unit")): r for r in s.get("recorded") or [] if isinstance(r, dict)}
    names = [p.get("name") for p in s.get("parameters") or [] if isinstance(p, dict)]
    rows, rec = [], []
    viewer = str(s.get("viewer") or viewer_requirement())
    kinds = (s.get("sensitivity") or {}).get("x") or {}
    for label in s.get("gains") or []:
        for w in worst.get(label) or []:
            state = (
                f"error: {w['error']}" if w.get("error")
                else f"diverged at t = {fmt(w.get('diverged_at'))} s" if w.get("diverged")
                else ""
            )  # fmt: skip
            x = w.get("x") or {}
            rows.append([label, str(w.get("sample")), num(w.get("value")), state,
                         *(num(x.get(n), 4) for n in names)])  # fmt: skip
    for r in recorded.values():
        name = f"sample {r.get('sample')}, {r.get('gains')} ({r.get('why')})"
        rrds = [(k, v) for k, v in r.items() if isinstance(v, str) and v.endswith(".rrd")]
        for kind, rel in rrds:  # the recording, and any other (a viewing copy) listed
            rec.append(recording_rows(out, f"{name} {kind}", rel, viewer))
        if not rrds:
            rec.append([name, str(r.get("recording_error", "not recorded")), "", ""])
    body = f"<p>Ordered by <code>{esc(metric)}</code>: {esc(worst.get('order', ''))}.</p>" + table(
        ["gains", "sample", metric, "state", *(f"{n} ({kinds.get(n, 'factor')})" for n in names)],
        rows,
        cls="worst",
    )
    if rec:
        body += "<h3>Recordings</h3>" + table(
            ["case", "recording", "size", "open with"], rec, cls="recordings"
        )
        tables = [
            [f"sample {r.get('sample')}, {r.get('gains')}",
             (f'<a href="{href(r["trajectory"])}">{esc(r["trajectory"])}</a>', "")]
            for r in recorded.values() if r.get("trajectory")
        ]  # fmt: skip
        if tables:
            body += table(["case", "trajectory table"], tables)
    else:
        body += '<p class="muted">No recordings (<code>--no-recordings</code>).</p>'
    return body


def parameters_section(s: dict[str, Any]) -> str:
    """The perturbed parameters as the campaign file draws them."""
    rows = [
        [str(p.get("name")), ", ".join(f"{k} = {v}" for k, v in p.items() if k != "name")]
        for p in s.get("parameters") or []
        if isinstance(p, dict)
    ]
    return table(["parameter", "distribution"], rows) if rows else "<p>None perturbed.</p>"


def _manifest(out: Path) -> dict[str, Any]:
    try:
        m = json.loads((out / "campaign.json").read_text())
    except (OSError, ValueError):
        return {}
    return m if isinstance(m, dict) else {}


def render_campaign(
    out: Path, summary: dict[str, Any], context: dict[str, Any] | None = None
) -> str:
    """The page of a campaign summary (``out``: the campaign's output directory)."""
    context = run_context() if context is None else context
    s = summary
    passed = bool(s.get("passed"))
    man = _manifest(out)
    prov = {"tool": man.get("tool") or stamp()["tool"], "created": s.get("created", "?"),
            "versions": man.get("versions") or stamp()["versions"]}  # fmt: skip
    header = (
        f"<h1>ftc campaign {esc(s.get('campaign', ''))} {verdict_badge(passed)}</h1>"
        f"<p>{esc(s.get('description') or '')}</p>"
        f'<p class="muted">{esc(s.get("samples"))} samples x {len(s.get("gains") or [])} '
        f"gains sets ({esc(', '.join(s.get('gains') or []))}) = {esc(s.get('runs'))} runs; "
        f"{esc(s.get('created', ''))}</p>"
    )
    phases = ", ".join(f"{k} {fmt(v)} s" for k, v in (s.get("phases_s") or {}).items())
    extra = [
        ["campaign file", str(s.get("source") or "")],
        ["fingerprint", (f"<code>{esc(s.get('fingerprint', ''))}</code>", "")],
        ["wall time", f"{fmt(s.get('wall_time_s'))} s ({phases})"],
        ["samples drawn from seed", str((man.get("spec") or {}).get("seed", "?"))],
    ]
    sections = [
        ("pass-rates", "Pass rates", pass_rate_section(s)),
        ("metrics", "Metrics", metrics_section(s)),
        ("sensitivity", "Sensitivity", sensitivity_section(out, s)),
        ("worst", "Worst cases", worst_section(out, s)),
        ("parameters", "Parameters", parameters_section(s)),
        ("provenance", "Provenance", provenance_section(prov, context, extra)),
    ]
    title = f"ftc campaign {s.get('campaign', '')}: {'PASS' if passed else 'FAIL'}"
    return page(title, header, sections)


def write_campaign_html(
    out: Path, summary: dict[str, Any], context: dict[str, Any] | None = None
) -> Path:
    """Write ``out/report.html`` atomically; returns its path."""
    return write_page(out / "report.html", render_campaign(out, summary, context))
