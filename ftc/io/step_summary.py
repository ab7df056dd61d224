"""The CI job summary: Markdown appended to the file ``GITHUB_STEP_SUMMARY`` names.

GitHub Actions shows that file on the job's summary page; any CI that sets the variable
to a file gets the same. ``ftc validate`` appends its verdict table
(:func:`ftc.io.report.markdown_summary`), ``ftc campaign`` its pass rates and worst cases
(:func:`ftc.campaign.markdown.markdown_summary`), ``ftc envelope`` its boundaries, certificates
and cost (:func:`ftc.envelope.markdown.markdown_summary`).
"""

from __future__ import annotations

import os
from pathlib import Path

from ftc.console import warn

__all__ = ["append_step_summary"]


def append_step_summary(text: str) -> Path | None:
    """Append ``text`` to the file ``GITHUB_STEP_SUMMARY`` names, if set; its path.

    A summary that cannot be written is a warning: it never changes the verdict.
    """
    target = os.environ.get("GITHUB_STEP_SUMMARY")
    if not target:
        return None
    try:
        with open(target, "a", encoding="utf-8") as fh:
            fh.write(text)
    except OSError as exc:
        warn(f"GITHUB_STEP_SUMMARY={target}: not written ({exc.strerror or exc})")
        return None
    return Path(target)
