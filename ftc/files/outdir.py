"""Output directories that one run owns: a lock, a manifest of what ftc wrote, cleaning.

``ftc validate --out DIR`` and ``ftc campaign --out DIR`` claim ``DIR`` (:func:`claim`)
before they write their first output there:

* **Lock.** ``DIR/.ftc.lock`` is locked (``flock``, exclusive, non-blocking) for the whole
  run; the kernel releases it when the process ends, even on SIGKILL. A second run into the
  same directory fails at once with one line naming the holder's pid.
* **Who wrote what.** ``DIR/.ftc-outputs.json`` records the run that owns the directory
  (``command``, ``run``: the identity of the run, ``label``), the files it writes
  (``files``, relative paths) and the names it may write (``patterns``, globs such as
  ``worst/s*_*.rrd``), written before the first output. A directory written before this
  manifest existed is identified by its known files (``report.json``: a validation and
  the names of its runs; ``campaign.json``: a campaign and its fingerprint).
* **Different run: refused.** A directory holding the outputs of another run is refused
  unless ``overwrite``. ``--overwrite`` removes exactly the previous run's files (those of
  its manifest, the matches of its patterns, the temporary files of its interrupted atomic
  writes, then its subdirectories if they are left empty) and nothing else: files of the
  user's in the same directory are never touched.
* **Same run.** A validation re-run with the same scenarios replaces its own previous
  outputs (they are removed first, so a re-run with ``--no-recordings`` leaves no stale
  recording); a campaign with the same fingerprint is left to :mod:`ftc.campaign.store`
  (``--resume`` continues it, otherwise it is refused).
"""

from __future__ import annotations

import fcntl
import json
import os
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import IO, Any

from ftc import FTCError, OutputError
from ftc.files.reading import read_json_object

LOCK = ".ftc.lock"
MANIFEST = ".ftc-outputs.json"

#: A campaign's manifest (:data:`ftc.campaign.store.MANIFEST`), read to recognise its directory.
CAMPAIGN_MANIFEST = "campaign.json"
#: What a campaign writes (besides its own ``.lock``), see :mod:`ftc.campaign.store`.
CAMPAIGN_FILES = (
    "campaign.json",
    "results.jsonl",
    "results.parquet",
    "summary.json",
    "report.html",
)
CAMPAIGN_PATTERNS = ("plots/sensitivity_*.png", "worst/s*_*.rrd", "worst/s*_*.parquet")
#: What a validation writes besides ``<run>.parquet`` and ``<run>.rrd``.
VALIDATE_FILES = ("report.json", "junit.xml", "report.html")
VALIDATE_PATTERNS = ("fig[0-9]_*.png",)


@dataclass(frozen=True)
class Owner:
    """The run whose outputs a directory holds."""

    command: str | None  # "validate", "campaign", or None when it cannot be identified
    run: str | None
    label: str
    files: tuple[str, ...] = ()
    patterns: tuple[str, ...] = ()


@dataclass
class OutputDir:
    """A claimed output directory (see :func:`claim`); releases its lock on :meth:`release`
    or at the end of a ``with`` block."""

    path: Path
    owner: Owner
    _lock: IO[str] | None = field(default=None, repr=False)

    def remove(self, patterns: tuple[str, ...]) -> list[str]:
        """Remove the files of this run that match ``patterns`` (e.g. the previous
        recordings of a campaign before new ones are written); the removed names."""
        return _remove(self.path, Owner(self.owner.command, self.owner.run, "", (), patterns))

    def release(self) -> None:
        """Release the lock (idempotent)."""
        lock, self._lock = self._lock, None
        if lock is not None and not lock.closed:
            fcntl.flock(lock, fcntl.LOCK_UN)
            lock.close()

    def __enter__(self) -> OutputDir:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _relative(name: object) -> str | None:
    """``name`` if it is a plain relative path inside the directory, else None."""
    if not isinstance(name, str) or not name or "\\" in name or "\0" in name:
        return None
    p = PurePosixPath(name)
    if p.is_absolute() or any(part in ("", ".", "..") for part in p.parts):
        return None
    return name


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def validation_id(names: list[str]) -> str:
    """The identity of a validation run: its scenario names, sorted."""
    return ",".join(sorted(names))


def validation_label(names: list[str]) -> str:
    shown = ", ".join(sorted(names)[:3]) + (", ..." if len(names) > 3 else "")
    return f"ftc validate of {len(names)} scenario(s): {shown}"


def owner_of(path: Path) -> Owner | None:
    """Who wrote the outputs in ``path``: its manifest, or for a directory written before
    manifests existed, its known files; None when it holds no ftc output."""
    path = Path(path)
    if (path / MANIFEST).exists():
        m = _read_json(path / MANIFEST)
        if isinstance(m, dict) and isinstance(m.get("command"), str):
            files = tuple(f for f in map(_relative, m.get("files") or []) if f)
            pats = tuple(p for p in map(_relative, m.get("patterns") or []) if p)
            return Owner(m["command"], str(m.get("run")), str(m.get("label", "?")), files, pats)
        return Owner(None, None, f"an unreadable {MANIFEST}", *_known(path))
    if (path / CAMPAIGN_MANIFEST).exists():
        m = read_json_object(path / CAMPAIGN_MANIFEST, "fingerprint")
        if m is not None:
            label = f"campaign {m.get('name', '?')}, fingerprint {str(m['fingerprint'])[:12]}"
            fp = str(m["fingerprint"])
            return Owner("campaign", fp, label, CAMPAIGN_FILES, CAMPAIGN_PATTERNS)
    if (path / "report.json").exists():
        rep = _read_json(path / "report.json")
        runs = rep.get("runs") if isinstance(rep, dict) else None
        if isinstance(runs, list) and all(isinstance(r, dict) and "name" in r for r in runs):
            names = [str(r["name"]) for r in runs]
            listed = [*VALIDATE_FILES, *(f"{n}{e}" for n in names for e in (".parquet", ".rrd"))]
            listed += [f for f in rep.get("figures") or [] if isinstance(f, str)]
            kept = tuple(f for f in map(_relative, listed) if f)
            label = validation_label(names)
            return Owner("validate", validation_id(names), label, kept, VALIDATE_PATTERNS)
    files, pats = _known(path)
    if any((path / f).exists() for f in files):
        return Owner(None, None, "ftc outputs of an unidentified run", files, pats)
    return None


def _known(path: Path) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Every name ftc gives its outputs (for a directory whose run cannot be identified);
    per-run ``.parquet`` and ``.rrd`` names are unknown then and stay."""
    return (*CAMPAIGN_FILES, *VALIDATE_FILES), (*CAMPAIGN_PATTERNS, *VALIDATE_PATTERNS)


def _remove(root: Path, owner: Owner) -> list[str]:
    """Remove ``owner``'s files under ``root`` (never a directory, never outside it)."""
    root_r = root.resolve()
    names: set[str] = set()
    for f in owner.files:
        names.add(f)
        names.update(_tmp_glob(root, f))
    for pat in owner.patterns:
        names.update(str(p.relative_to(root)) for p in root.glob(pat))
        names.update(_tmp_glob(root, pat))
    removed, parents = [], set()
    for name in sorted(names):
        p = root / name
        try:
            if p.is_symlink() or p.is_file():
                if p.parent.resolve() != root_r and root_r not in p.parent.resolve().parents:
                    continue  # a subdirectory that is a symlink out of the directory
                p.unlink()
                removed.append(name)
                if p.parent != root:
                    parents.add(p.parent)
        except FileNotFoundError:
            continue
    for d in sorted(parents, key=lambda d: len(d.parts), reverse=True):
        try:
            d.rmdir()  # only when empty: a user's file in plots/ keeps plots/
        except OSError:
            pass
    return removed


def _tmp_glob(root: Path, name: str) -> list[str]:
    """The temporary files an interrupted atomic write of ``name`` leaves
    (:func:`ftc.files.atomic.atomic_write`: ``.<name>.<random>.tmp`` beside it)."""
    p = PurePosixPath(name)
    pat = str(p.with_name(f".{p.name}.*.tmp"))
    return [str(q.relative_to(root)) for q in root.glob(pat)]


def _lock(path: Path) -> IO[str]:
    lock_path = path / LOCK
    try:
        fh = open(lock_path, "a+")  # held for the run
    except OSError as exc:
        raise OutputError(f"--out {path}: cannot write there ({exc.strerror or exc})") from None
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().split()
        fh.close()
        who = f"pid {holder[0]}, " if holder and holder[0].isdigit() else ""
        raise OutputError(
            f"--out {path} is in use by another ftc run ({who}lock {lock_path}); wait for it "
            "to finish or choose another --out"
        ) from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    return fh


def _write_manifest(path: Path, owner: Owner) -> None:
    from ftc.files.atomic import write_json_atomic
    from ftc.provenance import created

    write_json_atomic(
        path / MANIFEST,
        {
            "tool": "ftc",
            "command": owner.command,
            "run": owner.run,
            "label": owner.label,
            "created": created(),
            "pid": os.getpid(),
            "files": list(owner.files),
            "patterns": list(owner.patterns),
        },
    )


def claim(
    path: Path,
    owner: Owner,
    *,
    overwrite: bool = False,
    replace_same: bool = False,
) -> OutputDir:
    """Lock ``path`` for ``owner``'s run and make sure it holds no other run's outputs.

    Parameters
    ----------
    path
        The output directory (created).
    owner
        The run about to write there: its command, identity, label, files and patterns.
    overwrite
        Remove another run's outputs (only the files ftc wrote) instead of refusing.
    replace_same
        Remove the outputs of a previous run with the same identity (a validation
        re-run); otherwise they are kept (a campaign, resumed or refused by its store).

    Raises
    ------
    FTCError
        ``path`` is not a directory, or it holds the outputs of a different run and
        ``overwrite`` is not set (bad input: exit 2).
    OutputError
        ``path`` cannot be written, or another run holds its lock (exit 4).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FTCError(f"--out {path} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {path}: cannot write there ({exc.strerror or exc})") from None
    lock = _lock(path)
    try:
        prev = owner_of(path)
        keep = False
        if prev is not None:
            same = prev.command == owner.command and prev.run == owner.run
            if overwrite or (same and replace_same):
                _remove(path, prev)
            elif same:
                keep = (path / MANIFEST).exists()  # its manifest stays as it is
            else:
                what = (
                    f"a different campaign ({prev.label})"
                    if prev.command == owner.command == "campaign"
                    else f"the outputs of another run ({prev.label})"
                )
                raise FTCError(
                    f"--out {path} holds {what}; choose another --out or pass --overwrite "
                    "(it removes only the files ftc wrote there)"
                )
        if not keep:
            _write_manifest(path, owner)
    except BaseException:
        fcntl.flock(lock, fcntl.LOCK_UN)
        lock.close()
        raise
    return OutputDir(path, owner, lock)


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name the same existing file (through symlinks, ``..``, hard links
    or another spelling); False when either does not exist."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False
