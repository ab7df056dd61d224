"""An envelope's summary in Markdown, for a CI job summary (``GITHUB_STEP_SUMMARY``).

From ``envelope.json`` as written (:func:`ftc.envelope.run.build_report`): the boundaries
per criterion (and grid value), each certificate's coverage and contradictions, and the
search's cost. ``ftc envelope`` appends it through
:func:`ftc.io.step_summary.append_step_summary`, as ``ftc validate`` and ``ftc campaign``
do theirs; cells are made by :func:`ftc.campaign.markdown.md_cell`.
"""

from __future__ import annotations

from typing import Any

from ftc.campaign.markdown import md_cell, md_number

__all__ = ["markdown_summary"]


def _bounds(r: dict[str, Any], lo: float, hi: float) -> str:
    if r["status"] != "boundary":
        verb = "holds" if r["status"] == "holds" else "fails"
        return f"{verb} on [{md_number(lo)}, {md_number(hi)}]"
    return "; ".join(
        f"{'pass -> fail' if b['passes'] == 'below' else 'fail -> pass'} in "
        f"[{md_number(b['lo'])}, {md_number(b['hi'])}]"
        for b in r["boundaries"]
    )


def _certificate_rows(cert: dict[str, Any]) -> list[str]:
    rows = []
    if cert.get("certified") is not None:
        parts = [("nominal", cert)]
        if cert.get("box"):
            parts.append((f"box {cert['box']['label']}", cert["box"]))
        for label, c in parts:
            rows.append(
                f"| {md_cell(label)} | {'yes' if c['certified'] else 'no'} | {c['covered']} "
                f"| {c['diverged_covered']} diverged "
                f"| {'consistent' if c['consistent'] else '**CONTRADICTION**'} |"
            )
    sat = cert.get("saturation")
    if sat:
        rows.append(
            f"| saturation | {len(sat['regions'])} regions | {sat['covered']} covered, "
            f"{sat['inside']} inside | {len(sat['contradictions'])} contradict "
            f"| {'consistent' if sat['consistent'] else '**CONTRADICTION**'} |"
        )
    return rows


def markdown_summary(rep: dict[str, Any]) -> str:
    """The envelope's boundaries, certificates and cost as Markdown."""
    vary = rep.get("vary") or []
    q = vary[-1]
    cert = rep.get("certificate") or {}
    state = "complete" if rep.get("complete") else "incomplete"
    verdict = "consistent" if cert.get("consistent", True) else "CONTRADICTION"
    lines = [
        f"### ftc envelope {md_cell(rep.get('scenario', ''))} "
        f"(gains {md_cell(rep['gains']['name'])}): {state}, {verdict}",
        "",
        ", ".join(
            f"`{md_cell(v['quantity'])}` in [{md_number(v['lo'])}, {md_number(v['hi'])}]"
            for v in vary
        )
        + f" to {md_number(rep.get('resolution'))}",
        "",
        "| criterion | at | boundaries |",
        "|---|---|---|",
    ]
    for r in rep.get("results") or []:
        at = ", ".join(f"{k} = {md_number(v)}" for k, v in (r.get("at") or {}).items())
        lines.append(
            f"| {md_cell(r['criterion'])} | {md_cell(at) or '-'} "
            f"| {md_cell(_bounds(r, q['lo'], q['hi']))} |"
        )
    crow = _certificate_rows(cert)
    if crow:
        lines += ["", "| certificate | certified | covers | of them | verdict |",
                  "|---|---|---|---|---|", *crow]  # fmt: skip
    names = [v["quantity"] for v in vary]
    for c in (cert.get("saturation") or {}).get("contradictions") or []:
        at = ", ".join(f"{n} = {md_number(v)}" for n, v in zip(names, c["values"], strict=True))
        lines.append(f"\n- contradiction at {md_cell(at)}: {md_cell(c['why'])}")
    per = rep.get("runs_per_boundary")
    lines += [
        "",
        f"Cost: {rep.get('runs')} runs in {rep.get('rounds')} rounds"
        + (f", {md_number(per)} runs per boundary" if per is not None else "")
        + f", {md_number(rep.get('wall_time_s'))} s wall time.",
        "",
    ]
    return "\n".join(lines)
