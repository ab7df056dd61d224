"""`ftc design` (not implemented yet)."""

from __future__ import annotations

import argparse

from ftc import FTCError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rest", nargs="*")


def run(args: argparse.Namespace) -> int:
    raise FTCError("'design' is not implemented yet")
