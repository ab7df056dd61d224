"""A campaign's summary in Markdown, for a CI job summary (``GITHUB_STEP_SUMMARY``).

From ``summary.json`` as written (:func:`ftc.campaign.summary.build_summary`): per gains
set the pass rate with its exact Clopper-Pearson interval
(:func:`ftc.campaign.statistics.format_rate`) and the required rate judged on the lower
bound, each criterion's own rate when there are several, then the worst cases with their
parameters and recordings. ``ftc campaign`` appends it through
:func:`ftc.io.step_summary.append_step_summary`.
"""

from __future__ import annotations

import html
import math
from typing import Any

from ftc.campaign.statistics import format_rate

__all__ = ["markdown_summary", "md_cell", "md_code", "md_number"]


def md_number(v: Any) -> str:
    """A number to 4 significant digits; ``nan`` for None or NaN."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "nan"
    return f"{v:.4g}"


def md_cell(text: object) -> str:
    """A table cell: newlines flattened, pipes escaped, and ``& < >`` as entities (a CI
    page renders HTML inside Markdown)."""
    return html.escape(" ".join(str(text).split()), quote=False).replace("|", "\\|")


def md_code(text: object) -> str:
    """A table cell as a code span: newlines flattened, backticks dropped, pipes escaped.
    Inside a code span ``& < >`` are shown as they are, so they are not escaped (an entity
    there would be shown literally, ``&lt;=``)."""
    return "`" + " ".join(str(text).split()).replace("`", "").replace("|", "\\|") + "`"


def markdown_summary(s: dict[str, Any]) -> str:
    """The campaign's pass rates, intervals and worst cases as Markdown."""
    verdict = "PASS" if s.get("passed") else "FAIL"
    conf = 100 * float((s.get("verdict") or {}).get("confidence", 0.95))
    lines = [
        f"### ftc campaign {md_cell(s.get('campaign', ''))}: {verdict}",
        "",
        f"{s.get('samples')} samples x {len(s.get('gains') or [])} gains sets = "
        f"{s.get('runs')} runs",
        "",
        f"| gains | criterion | passed | rate ({conf:g} % CI) | diverged | required | verdict |",
        "|---|---|---:|---|---:|---|---|",
    ]
    for label, pr in (s.get("pass_rate") or {}).items():
        n = int(pr["runs"])
        req = pr.get("required")
        met = pr.get("met")
        lines.append(
            f"| {md_cell(label)} | all | {pr['passed']} of {n} | {format_rate(pr['passed'], n)} "
            f"| {pr['diverged']} | {'-' if req is None else f'>= {100 * req:g} %'} "
            f"| {'-' if met is None else 'met' if met else '**NOT met**'} |"
        )
        crits = pr.get("criteria") or []
        for cr in crits if len(crits) > 1 else []:
            lines.append(
                f"| {md_cell(label)} | {md_code(cr['criterion'])} | {cr['passed']} of {n} "
                f"| {format_rate(cr['passed'], n)} | | | |"
            )
    worst = s.get("worst") or {}
    metric = md_cell(worst.get("metric", ""))
    recorded = {r.get("unit"): r for r in s.get("recorded") or [] if isinstance(r, dict)}
    rows = []
    for label in s.get("gains") or []:
        for w in worst.get(label) or []:
            state = (
                f"error: {w['error']}" if w.get("error")
                else f"diverged at t = {md_number(w.get('diverged_at'))} s" if w.get("diverged")
                else md_number(w.get("value"))
            )  # fmt: skip
            x = ", ".join(f"{k} = {md_number(v)}" for k, v in (w.get("x") or {}).items())
            rec = (recorded.get(w.get("unit")) or {}).get("recording")
            rows.append(
                f"| {md_cell(label)} | {w.get('sample')} | {md_cell(state)} | {md_cell(x)} "
                f"| {f'`{md_cell(rec)}`' if rec else '-'} |"
            )
    if rows:
        lines += [
            "",
            f"Worst cases by `{metric}`:",
            "",
            f"| gains | sample | {metric} | parameters | recording |",
            "|---|---:|---|---|---|",
            *rows,
        ]
    lines += ["", "The full report: `report.html` beside `summary.json`."]
    return "\n".join(lines) + "\n"
