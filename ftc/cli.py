"""The ``ftc`` command line: it parses arguments and calls the library, nothing more.

Every subcommand lives in ``ftc/commands/<name>.py`` with ``add_arguments(parser)`` and
``run(args) -> int``. A user's mistake (:class:`ftc.FTCError`) is printed as one line
``ftc <command>: error: ...`` with exit status 2, never a traceback; an :class:`OSError`
(an output that cannot be written: disk full, permissions) likewise, with exit status 4.
stdout goes through :mod:`ftc.output_guard`: a closed pipe or a failing stdout drops the
remaining lines, never the work or the exit status.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from types import ModuleType

from ftc import FTCError, __version__
from ftc.console import captured_stderr, say
from ftc.output_guard import guarded_stdout

#: Exit status when the environment failed (an OSError: disk full, permissions, I/O).
EXIT_OS_ERROR = 4

#: Subcommand name -> (module, one-line help).
COMMANDS: dict[str, tuple[str, str]] = {
    "model": ("ftc.commands.model", "print the T-S model built from physical parameters"),
    "design": ("ftc.commands.design", "design certified observer and PID-FTTC gains by LMIs"),
    "certify": ("ftc.commands.certify", "certify a gains file on the closed-loop error system"),
    "validate": ("ftc.commands.validate", "run validation scenarios on the MuJoCo plant"),
    "inspect": ("ftc.commands.inspect", "summarise a Rerun recording without a viewer"),
    "campaign": ("ftc.commands.campaign", "run a robustness campaign (local or Dask)"),
}


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, ModuleType]]:
    parser = argparse.ArgumentParser(
        prog="ftc",
        description="Validation suite for the adaptive PID fault-tolerant tracking controller "
        "of Elouni et al. on a MuJoCo flexible joint robot.",
    )
    parser.add_argument("--version", action="version", version=f"ftc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules: dict[str, ModuleType] = {}
    for name, (modname, help_text) in COMMANDS.items():
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(p)
        modules[name] = mod
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    with captured_stderr():  # libraries' logging never reaches the user's stderr
        return _run(modules[args.command], args)


def _run(mod: ModuleType, args: argparse.Namespace) -> int:
    """Run one subcommand; a user's mistake is one line on stderr, never a traceback."""
    try:
        # stdout may go away (ftc validate | head -1, a full disk): the lines are dropped,
        # the work goes on and the exit status stays the verdict's
        with guarded_stdout() as out:
            code = int(mod.run(args) or 0)
        if out.error is not None and not out.reader_gone:
            why = getattr(out.error, "strerror", None) or out.error
            say(f"ftc {args.command}: warning: stdout failed ({why}); later lines dropped")
        return code
    except FTCError as exc:
        say(f"ftc {args.command}: error: {exc}")
        return 2
    except KeyboardInterrupt:
        say(f"ftc {args.command}: interrupted")
        return 130
    except OSError as exc:
        # the environment failed: an output could not be written (disk full, permissions,
        # I/O error; the file under its final name is untouched), exit 4
        where = f": {exc.filename}" if exc.filename else ""
        say(f"ftc {args.command}: error: {exc.strerror or exc}{where}")
        return EXIT_OS_ERROR


if __name__ == "__main__":
    sys.exit(main())
