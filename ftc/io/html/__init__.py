"""Self-contained HTML reports: ``report.html`` of ``ftc validate``, of a campaign and of an
envelope.

One file each, no network needed to open it (inline style, figures as ``data:`` URIs, no
script); every user string escaped. See docs/report.md.
"""

from ftc.io.html.campaign import render_campaign, write_campaign_html
from ftc.io.html.envelope import render_envelope, write_envelope_html
from ftc.io.html.validation import render_validation, write_validation_html

__all__ = [
    "render_campaign",
    "render_envelope",
    "render_validation",
    "write_campaign_html",
    "write_envelope_html",
    "write_validation_html",
]
