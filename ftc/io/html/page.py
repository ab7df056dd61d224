"""The pieces of a self-contained HTML page: escaping, tables, embedded images, the file.

Every report page is one file that opens from a CI artefact with no network: the style
sheet is inline, figures are embedded as ``data:`` URIs (base64 PNG), there is no script
and no reference to anything outside the file except relative links to the run's own
outputs (recordings, tables) beside it. Every string that comes from a user's file
(scenario and campaign names and descriptions, criterion notes, file names) goes through
:func:`esc` (``html.escape``, quotes included) before it reaches the page, so a
``<script>`` in a description is shown as text, never run.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

from ftc.files.atomic import write_bytes_atomic

__all__ = [
    "Cell",
    "esc",
    "fmt",
    "href",
    "image",
    "page",
    "section",
    "table",
    "verdict_badge",
    "write_page",
]

#: A table cell: plain text (escaped) or ``(html, css_class)`` already built with :func:`esc`.
Cell = str | tuple[str, str]

STYLE = """
:root { --pass: #1a7f37; --fail: #cf222e; --muted: #57606a; --line: #d0d7de; }
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; margin: 0;
       color: #1f2328; background: #fff; }
header { padding: 18px 28px; border-bottom: 1px solid var(--line); background: #f6f8fa; }
header h1 { margin: 0 0 4px 0; font-size: 22px; }
nav { padding: 8px 28px; border-bottom: 1px solid var(--line); }
nav a { margin-right: 14px; color: #0969da; text-decoration: none; }
main { padding: 0 28px 40px 28px; max-width: 1400px; }
section { margin-top: 26px; }
h2 { font-size: 18px; border-bottom: 1px solid var(--line); padding-bottom: 4px; }
h3 { font-size: 15px; margin: 18px 0 6px 0; }
table { border-collapse: collapse; margin: 6px 0 12px 0; }
th, td { border: 1px solid var(--line); padding: 3px 8px; text-align: left;
         vertical-align: top; }
th { background: #f6f8fa; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.pass, span.pass { color: var(--pass); font-weight: 600; }
td.fail, span.fail { color: var(--fail); font-weight: 600; }
tr.fail td { background: #ffebe9; }
.muted { color: var(--muted); }
.badge { display: inline-block; padding: 2px 10px; border-radius: 12px; color: #fff;
         font-weight: 700; }
.badge.pass { background: var(--pass); color: #fff; }
.badge.fail { background: var(--fail); color: #fff; }
code, pre { font-family: ui-monospace, SFMono-Regular, Menlo, monospace; font-size: 12.5px; }
pre { background: #f6f8fa; padding: 8px 10px; border: 1px solid var(--line);
      overflow-x: auto; white-space: pre-wrap; }
figure { margin: 12px 0 22px 0; }
figure img { max-width: 100%; height: auto; border: 1px solid var(--line); }
figcaption { color: var(--muted); font-size: 13px; }
details { margin: 4px 0 10px 0; } summary { cursor: pointer; color: #0969da; }
"""


def esc(value: object) -> str:
    """``str(value)`` with ``& < > " '`` escaped: safe as element text and in quoted
    attribute values."""
    return html.escape(str(value), quote=True)


def fmt(v: object, digits: int = 4) -> str:
    """A number for people: ``digits`` significant digits; ``nan`` for None or NaN,
    ``inf``/``-inf`` spelled so; anything else as its (unescaped) string."""
    if v is None:
        return "nan"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.{digits}g}"
    return str(v)


def href(name: str) -> str:
    """A relative link to a file beside the page (path segments percent-encoded, then
    escaped for the attribute)."""
    return esc(quote(name, safe="/"))


def _cell(c: Cell, tag: str) -> str:
    if isinstance(c, tuple):
        body, cls = c
        return f'<{tag} class="{esc(cls)}">{body}</{tag}>' if cls else f"<{tag}>{body}</{tag}>"
    return f"<{tag}>{esc(c)}</{tag}>"


def table(
    headers: Sequence[str],
    rows: Iterable[Sequence[Any]],
    cls: str = "",
    row_classes: Sequence[str] | None = None,
) -> str:
    """An HTML table; header and plain cells escaped, ``(html, class)`` cells kept as built
    (no header row when every header is empty)."""
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = []
    for i, row in enumerate(rows):
        rc = row_classes[i] if row_classes is not None and i < len(row_classes) else ""
        tr = f'<tr class="{esc(rc)}">' if rc else "<tr>"
        body.append(tr + "".join(_cell(c, "td") for c in row) + "</tr>")
    attr = f' class="{esc(cls)}"' if cls else ""
    thead = f"<thead><tr>{head}</tr></thead>" if any(headers) else ""
    return f"<table{attr}>{thead}<tbody>{''.join(body)}</tbody></table>"


def num(v: object, digits: int = 4) -> tuple[str, str]:
    """A right-aligned numeric cell."""
    return esc(fmt(v, digits)), "num"


def verdict_badge(passed: bool | None) -> str:
    """PASS / FAIL as a coloured badge (``-`` when there is no verdict)."""
    if passed is None:
        return '<span class="muted">-</span>'
    word = "pass" if passed else "fail"
    return f'<span class="badge {word}">{word.upper()}</span>'


def image(path: Path, alt: str, caption: str = "") -> str:
    """A PNG embedded as a ``data:`` URI in a ``<figure>`` (nothing fetched when opened)."""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    return f'<figure><img src="data:image/png;base64,{data}" alt="{esc(alt)}">{cap}</figure>'


def section(ident: str, title: str, body: str) -> str:
    """A titled section with an anchor (``ident`` is ours, never a user's string)."""
    return f'<section id="{esc(ident)}"><h2>{esc(title)}</h2>{body}</section>'


def page(title: str, header: str, sections: Sequence[tuple[str, str, str]]) -> str:
    """The whole document: ``sections`` are ``(id, title, body html)``, linked from a
    navigation bar by anchors (no script)."""
    nav = "".join(f'<a href="#{esc(i)}">{esc(t)}</a>' for i, t, _ in sections)
    body = "".join(section(i, t, b) for i, t, b in sections)
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        # no network, ever: nothing but inline style and data: images may load
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
        "img-src data:; style-src 'unsafe-inline'\">"
        f"<title>{esc(title)}</title><style>{STYLE}</style></head>"
        f"<body><header>{header}</header><nav>{nav}</nav><main>{body}</main></body></html>\n"
    )


def write_page(path: Path, text: str) -> Path:
    """Write the page atomically (:func:`ftc.files.atomic.write_bytes_atomic`, its size
    checked before the rename)."""
    write_bytes_atomic(path, text.encode("utf-8"))
    return path
