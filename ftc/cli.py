"""The ``ftc`` command line: it parses arguments and calls the library, nothing more.

Every subcommand lives in ``ftc/commands/<name>.py`` with ``add_arguments(parser)`` and
``run(args) -> int``. The exit statuses are those of :mod:`ftc.errors`: an
:class:`ftc.FTCError` is printed as one line ``ftc <command>: error: ...`` with its kind's
exit status (2 bad input, 3 infeasible or uncertified design, 4 the environment failed),
never a traceback; an :class:`OSError` (an output that cannot be written: disk full,
permissions) likewise, with exit status 4; Ctrl-C is 130. Any other exception is a bug in
ftc (exit 70): its traceback, then what the libraries wrote to stderr during the command
(:func:`ftc.console.captured_text`), then one line saying so. stdout goes through
:mod:`ftc.output_guard`: a closed pipe or a failing stdout drops the remaining lines,
never the work or the exit status.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback
from types import ModuleType

from ftc import FTCError, __version__
from ftc.console import captured_stderr, captured_text, say
from ftc.errors import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OUTPUT
from ftc.output_guard import guarded_stdout
from ftc.provenance import record_invocation

#: Exit status when the environment failed (an OSError: disk full, permissions, I/O).
EXIT_OS_ERROR = EXIT_OUTPUT

#: Subcommand name -> (module, one-line help).
COMMANDS: dict[str, tuple[str, str]] = {
    "model": ("ftc.commands.model", "print the T-S model built from physical parameters"),
    "design": ("ftc.commands.design", "design certified observer and PID-FTTC gains by LMIs"),
    "certify": ("ftc.commands.certify", "certify a gains file on the closed-loop error system"),
    "validate": ("ftc.commands.validate", "run validation scenarios on the MuJoCo plant"),
    "inspect": ("ftc.commands.inspect", "summarise a Rerun recording without a viewer"),
    "campaign": ("ftc.commands.campaign", "run a robustness campaign (local or Dask)"),
    "compare": ("ftc.commands.compare", "compare a report.json with a baseline's metrics"),
    "envelope": ("ftc.commands.envelope", "find where each criterion starts to fail (envelope)"),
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
    record_invocation(sys.argv[1:] if argv is None else list(argv))  # for the reports
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    with captured_stderr():  # libraries' logging never reaches the user's stderr
        return _run(modules[args.command], args)


def _run(mod: ModuleType, args: argparse.Namespace) -> int:
    """Run one subcommand and return its exit status (:mod:`ftc.errors`).

    A user's mistake, an infeasible design or a failing environment is one line on stderr,
    never a traceback; a bug (any other exception) is its traceback, the libraries'
    captured stderr and one line, exit status 70.
    """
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
        return exc.exit_code
    except KeyboardInterrupt:
        say(f"ftc {args.command}: interrupted")
        return EXIT_INTERRUPTED
    except OSError as exc:
        # the environment failed: an output could not be written (disk full, permissions,
        # I/O error; the file under its final name is untouched), exit 4
        where = f": {exc.filename}" if exc.filename else ""
        say(f"ftc {args.command}: error: {exc.strerror or exc}{where}")
        return EXIT_OS_ERROR
    except Exception:
        _internal_error(args.command)
        return EXIT_INTERNAL


def _internal_error(command: str) -> None:
    """Report a bug: the traceback, what the libraries wrote to stderr, then one line."""
    say(traceback.format_exc())
    library = captured_text().rstrip("\n")
    if library:
        say("what the libraries wrote to stderr during the command:")
        say(library)
    say(f"ftc {command}: internal error (a bug in ftc; please report it with the traceback above)")


if __name__ == "__main__":
    sys.exit(main())
