"""Errors by kind, each with the exit status the command line gives it.

=====  ==============================================================================
exit   meaning
=====  ==============================================================================
0      success: every criterion passed, the design or gains are certified
1      a verdict: a criterion or a required pass rate failed, a run diverged
       (``ftc validate``, ``ftc campaign``), a report moved from its baseline
       (``ftc compare``)
2      bad input (:class:`InputError`, or :class:`FTCError` itself): a file, option or
       value the user gave is wrong (a malformed ``--scheduler`` address included);
       reported before any work starts, nothing written
3      a design problem (:class:`DesignError`): the LMIs are infeasible, not solved to
       optimality or fail the numpy re-check, or the gains are not certified
       (``ftc design``, ``ftc certify``; ``ftc validate`` / ``ftc campaign`` when a
       scenario's ``controller.gains = "design"`` cannot be designed)
4      the environment failed (:class:`OutputError`, or an :class:`OSError`): an output
       cannot be written (disk full, permissions, a path through a regular file), an
       output directory is in use by another run, a well-formed ``--scheduler`` address
       refuses, does not resolve, is not a Dask scheduler or never answers, worker
       processes keep dying
70     internal error (:class:`InternalError` or any other exception): a bug in ftc; the
       traceback is printed, then what the libraries wrote to stderr, then one line
130    interrupted (Ctrl-C)
=====  ==============================================================================

:class:`FTCError` is the base of the user-facing kinds; the CLI prints its message as one
line ``ftc <command>: error: ...`` and exits with its :attr:`~FTCError.exit_code`. Raised as
such it means bad input, which is what most of ftc's checks are. :class:`InternalError` is
deliberately not an :class:`FTCError`: code that handles the user's mistakes never swallows
a bug, and the CLI reports it with its traceback.

A message re-worded on its way up keeps its kind: ``raise type(exc)(f"where: {exc}")``.
"""

from __future__ import annotations

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_CRITERIA_FAILED",
    "EXIT_DESIGN",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_OUTPUT",
    "DesignError",
    "FTCError",
    "InputError",
    "InternalError",
    "OutputError",
]

EXIT_OK = 0
EXIT_CRITERIA_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_DESIGN = 3
EXIT_OUTPUT = 4
EXIT_INTERNAL = 70
EXIT_INTERRUPTED = 130


class FTCError(Exception):
    """A user-facing error: one line on stderr, exit status :attr:`exit_code`.

    Raised as such it is bad input (exit 2); the subclasses say other kinds.
    """

    exit_code: int = EXIT_BAD_INPUT


class InputError(FTCError):
    """Bad input: a file, option or value the user gave (exit 2)."""

    exit_code = EXIT_BAD_INPUT


class DesignError(FTCError):
    """The LMIs are infeasible or the gains are not certified (exit 3)."""

    exit_code = EXIT_DESIGN


class OutputError(FTCError):
    """The environment failed: an output cannot be written, an output directory is in use,
    a scheduler does not answer (exit 4)."""

    exit_code = EXIT_OUTPUT


class InternalError(RuntimeError):
    """An invariant of ftc itself is broken: a bug, never the user's mistake (exit 70)."""

    exit_code = EXIT_INTERNAL
