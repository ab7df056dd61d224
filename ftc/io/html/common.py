"""Sections every report page shares: provenance and the recordings with their command."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ftc.io.html.page import esc, href, table
from ftc.provenance import command_line, git_commit

__all__ = ["file_size", "provenance_section", "recording_rows", "run_context"]


def run_context() -> dict[str, Any]:
    """What a report page adds to its JSON's provenance: the command line and the git
    commit of the ftc source (None outside a checkout)."""
    return {"command": command_line(), "git": git_commit()}


def file_size(path: Path) -> str:
    """``12.3 MB`` (``missing`` when the file is not there)."""
    try:
        n = float(path.stat().st_size)
    except OSError:
        return "missing"
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n} B"


def recording_rows(out: Path, name: str, rel: str, viewer: str) -> list[Any]:
    """One row of the recordings table: the run, a link to the file, its size, the command
    that opens it in the Rerun viewer of the version that wrote it."""
    link = (f'<a href="{href(rel)}">{esc(rel)}</a>', "")
    version = viewer.split("==", 1)[-1]
    cmd = (
        f"<code>rerun {esc(rel)}</code>"
        f'<br><span class="muted">viewer: <code>pip install {esc(viewer)}</code> '
        f"(rerun {esc(version)})</span>",
        "",
    )
    return [name, link, (esc(file_size(out / rel)), "num"), cmd]


def provenance_section(prov: dict[str, Any], context: dict[str, Any], extra: list[Any]) -> str:
    """Tool, time, command line, git commit, ``extra`` rows, then the library versions."""
    git = context.get("git")
    commit = (
        "not a git checkout"
        if not git
        else f"{git['commit']}" + (" (uncommitted changes)" if git.get("dirty") else "")
    )
    rows: list[Any] = [
        ["tool", str(prov.get("tool", "ftc"))],
        ["created", str(prov.get("created", "?"))],
        ["command line", (f"<code>{esc(context.get('command', '?'))}</code>", "")],
        ["git commit", (f"<code>{esc(commit)}</code>", "")],
        *extra,
    ]
    versions = prov.get("versions") or {}
    vrows = [[k, (f"<code>{esc(v)}</code>", "")] for k, v in versions.items()]
    return (
        table(["", ""], rows, cls="prov")
        + "<h3>Versions</h3>"
        + table(["package", "version"], vrows)
    )
