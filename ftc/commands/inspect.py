"""``ftc inspect FILE.rrd``: what a Rerun recording holds, read back without a viewer.

Prints the recording's identity, its time range, every series with count / min / max /
mean, the static entities (robot geometry, run information) and the text events. The file
is decoded with rerun's own reader (:mod:`ftc.io.recording_reader`) in a child process
(:mod:`ftc.io.recording_child`): a corrupt file can make rerun's Rust decoder abort its
process, which must not be ``ftc``'s. ``--json`` prints the same as one JSON object. A
missing, truncated, non-rrd or corrupt file is a one-line error (exit status 2), a decoder
crash included; a file without footer (an interrupted write) is one too unless
``--allow-incomplete``.
"""

from __future__ import annotations

import argparse
import json

from ftc.io.recording_child import summarise_isolated
from ftc.io.recording_reader import format_summary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``ftc inspect``."""
    parser.add_argument("file", metavar="FILE.rrd", help="Rerun recording to summarise")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--allow-incomplete",
        action="store_true",
        help="read a recording without footer (an interrupted write) as far as it was flushed",
    )


def run(args: argparse.Namespace) -> int:
    """Summarise the recording; 0 on success (errors are raised as FTCError)."""
    summary = summarise_isolated(args.file, allow_incomplete=args.allow_incomplete)
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_summary(summary))
    return 0
