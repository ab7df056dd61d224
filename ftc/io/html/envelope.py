"""``report.html`` of ``ftc envelope``: the boundaries per criterion, the figure, the
certificates' coverage, the search's cost and provenance, from ``envelope.json`` alone.

Self-contained like the other pages (:mod:`ftc.io.html.page`): inline style, the figure as a
``data:`` URI, no script, every string from the user's files escaped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ftc.io.html.common import provenance_section, run_context
from ftc.io.html.page import esc, image, num, page, table, verdict_badge, write_page

__all__ = ["render_envelope", "write_envelope_html"]


def _boundary_rows(rep: dict[str, Any]) -> list[list[Any]]:
    rows: list[list[Any]] = []
    for r in rep.get("results") or []:
        at = ", ".join(f"{k} = {v:g}" for k, v in (r.get("at") or {}).items())
        bounds = r.get("boundaries") or []
        if not bounds:
            rows.append([r["criterion"], at, r.get("status", ""), "", "", ""])
        for b in bounds:
            rows.append([
                r["criterion"], at, r.get("status", ""), num(b["lo"], 5), num(b["hi"], 5),
                f"passes {b['passes']}",
            ])  # fmt: skip
    return rows


def _saturation_section(rep: dict[str, Any], sat: dict[str, Any]) -> str:
    """Which region of the saturation certificate covers which point, and the
    contradictions (docs/envelope.md)."""
    names = [q["quantity"] for q in rep.get("vary") or []]
    bad = {tuple(c["values"]): c["why"] for c in sat.get("contradictions") or []}
    head = (
        f"<p>Saturation certificate (docs/saturation.md): {esc(sat['covered'])} of the "
        f"{esc(sat['checked'])} points under a voltage limit covered, {esc(sat['inside'])} "
        f"inside a certified region (decay at least {esc(sat.get('min_decay'))} 1/s), "
        f"{esc(len(bad))} contradictions: "
        + verdict_badge(bool(sat.get("consistent"))) + "</p>"
    )
    rows: list[list[Any]] = []
    classes = []
    for reg in sat.get("regions") or []:
        for values, level in zip(reg["points"], reg["level"], strict=True):
            why = bad.get(tuple(values), "")
            rows.append([
                ", ".join(f"{n} = {v:g}" for n, v in zip(names, values, strict=True)),
                num(reg["voltage_limit"]), num(reg["reference"]), num(reg["fault"]),
                num(reg["decay_rate"]), num(reg["beta"]), num(level),
                why or "criteria hold",
            ])  # fmt: skip
            classes.append("fail" if why else "")
    cols = ["point", "V [V]", "|u| [V]", "|f| [V]", "decay [1/s]", "theta_l error in E [rad]",
            "zeta0' P zeta0", "verdict"]  # fmt: skip
    body = table(cols, rows, row_classes=classes) if rows else ""
    rest = [[r, num(n)] for r, n in (sat.get("not_covered") or {}).items()]
    rest += [[o["reason"] + " at " + ", ".join(f"{v:g}" for v in o["values"]), num(1)]
             for o in sat.get("outside") or []]  # fmt: skip
    other = table(["not inside a certified region", "points"], rest) if rest else ""
    return head + body + other


def _certificate_section(rep: dict[str, Any]) -> str:
    cert = rep.get("certificate") or {}
    if not cert:
        return '<p class="muted">No certificate checked.</p>'
    rows = [[k, (f"<code>{esc(v)}</code>", "")] for k, v in cert.items() if k != "saturation"]
    sat = cert.get("saturation")
    extra = _saturation_section(rep, sat) if sat else ""
    return table(["", ""], rows, cls="prov") + extra


def render_envelope(out: Path, rep: dict[str, Any], context: dict[str, Any] | None = None) -> str:
    """The page of one envelope (``rep``: ``envelope.json``'s content; ``out``: its
    directory, where the figure ``envelope.png`` is looked for)."""
    context = context if context is not None else run_context()
    vary = ", ".join(
        f"{q['quantity']} in [{q['lo']:g}, {q['hi']:g}]" for q in rep.get("vary") or []
    )
    done = "complete" if rep.get("complete") else "incomplete (--resume continues)"
    header = (
        f"<h1>ftc envelope {esc(rep.get('scenario', ''))}</h1>"
        f"<p>{esc(vary)} to {esc(rep.get('resolution', ''))}, gains "
        f"<code>{esc(rep['gains']['name'])}</code>: {esc(done)}; {esc(rep.get('runs', 0))} "
        f"runs in {esc(rep.get('rounds', 0))} rounds.</p>"
    )
    fig = out / "envelope.png"
    figure = (
        image(fig, alt="envelope", caption="each criterion's margin along the quantity "
              "(one quantity) or the tolerated region and its boundary (two)")  # fmt: skip
        if fig.is_file()
        else '<p class="muted">No figure (no point evaluated).</p>'
    )
    cost = [
        ["runs", num(rep.get("runs"))],
        ["rounds", num(rep.get("rounds"))],
        ["runs per boundary point", num(rep.get("runs_per_boundary"), 3)],
        ["wall time [s]", num(rep.get("wall_time_s"), 4)],
    ]
    sections = [
        (
            "boundaries",
            "Boundaries",
            table(["criterion", "at", "status", "from", "to", "side"], _boundary_rows(rep)),
        ),
        ("figure", "Figure", figure),
        ("certificate", "Certificates", _certificate_section(rep)),
        ("cost", "Search", table(["", ""], cost, cls="prov")),
        ("provenance", "Provenance", provenance_section(rep, context, [])),
    ]
    return page(f"ftc envelope {rep.get('scenario', '')}", header, sections)


def write_envelope_html(
    out: Path, rep: dict[str, Any], context: dict[str, Any] | None = None
) -> Path:
    """Write ``out/report.html`` atomically; returns its path."""
    return write_page(out / "report.html", render_envelope(out, rep, context))
