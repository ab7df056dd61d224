"""Campaign results on disk: a manifest, an append-only JSON Lines log, a final table.

An output directory holds::

    campaign.json     manifest: fingerprint, name, plan (samples, gains, batches), versions
    results.jsonl     one JSON object per finished (sample, gains) unit, appended and
                      flushed (fsync) after every finished batch
    results.parquet   the same rows sorted by unit, flattened (written when complete)
    .lock             held (flock) while a campaign writes here

Crash safety: rows are only ever appended. A process killed mid-write can leave a torn
last line (no newline or not valid JSON); opening a :class:`ResultStore` detects it and
cuts the file back to the last complete row before anything is appended. Each unit is written
at most once: rows are keyed by unit, and a unit already present is never written again
(so a batch that Dask ran twice, or that was re-run after a kill, adds nothing new).
A directory holding another campaign (a different fingerprint) is refused.

Each file has one reader here: :func:`read_rows` for ``results.jsonl`` (the store, the
summary's :func:`iter_rows` and the table all go through it) and :func:`load_manifest` for
``campaign.json`` (also what :func:`ftc.files.outdir.owner_of` recognises a campaign by).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ftc import FTCError, OutputError
from ftc.files.atomic import atomic_write, check_parquet, write_bytes_atomic
from ftc.files.reading import read_json_object
from ftc.io.report import json_safe

MANIFEST = "campaign.json"
RESULTS = "results.jsonl"
TABLE = "results.parquet"
LOCK = ".lock"
#: Files and directories a campaign writes (what ``--overwrite`` removes).
OUTPUTS = (MANIFEST, RESULTS, TABLE, "summary.json", "report.html")


def dumps_row(row: dict[str, Any]) -> str:
    """One row as a single JSON line (NaN and inf as null; floats round-trip exactly)."""
    return json.dumps(json_safe(row), separators=(",", ":"), allow_nan=False)


class ResultStore:
    """The results of one campaign in one directory; see the module docstring.

    Parameters
    ----------
    out
        Output directory (created).
    fingerprint
        The campaign's fingerprint (:meth:`ftc.config.campaign.Campaign.fingerprint`).
    manifest
        JSON-ready manifest written as ``campaign.json`` when the directory is new.
    resume
        Continue a campaign already in ``out``. Without it, a directory that already holds
        results is refused (so nothing is overwritten by accident).
    overwrite
        Remove a previous campaign's outputs first.
    """

    def __init__(
        self,
        out: Path,
        fingerprint: str,
        manifest: dict[str, Any],
        resume: bool = False,
        overwrite: bool = False,
    ) -> None:
        self.out = Path(out)
        self.fingerprint = fingerprint
        if self.out.exists() and not self.out.is_dir():
            raise FTCError(f"--out {self.out} exists and is not a directory")
        self.out.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.out / LOCK, "a")  # held for the store's life
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            raise OutputError(f"another campaign is writing to {self.out}") from None
        try:
            self._open(manifest, resume, overwrite)
        except BaseException:
            self.close()
            raise

    def _open(self, manifest: dict[str, Any], resume: bool, overwrite: bool) -> None:
        mpath = self.out / MANIFEST
        if overwrite:
            for name in OUTPUTS:
                (self.out / name).unlink(missing_ok=True)
        if mpath.exists():
            old = load_manifest(mpath)
            if old is None:
                raise FTCError(f"{mpath} is not a campaign manifest; choose another --out")
            old_fp = old["fingerprint"]
            if old_fp != self.fingerprint:
                raise FTCError(
                    f"--out {self.out} holds a different campaign ({old.get('name', '?')}, "
                    f"fingerprint {str(old_fp)[:12]}); choose another --out or pass --overwrite"
                )
            if not resume:
                raise FTCError(
                    f"--out {self.out} already holds this campaign; pass --resume to continue "
                    "it or --overwrite to start again"
                )
        else:
            stray = [p.name for p in self.out.iterdir() if p.name in (RESULTS, TABLE)]
            if stray:
                raise FTCError(f"--out {self.out} holds {stray[0]} without a {MANIFEST}")
            write_bytes_atomic(mpath, json.dumps(json_safe(manifest), indent=2).encode())
        self.done: set[int] = set()
        self.n_torn = 0
        path = self.out / RESULTS
        if path.exists():
            good = 0
            for stored in read_rows(path, strict=True):
                self.done.add(stored.unit)
                good = stored.offset + stored.size
            if good < path.stat().st_size:
                self.n_torn = 1
                with path.open("r+b") as fh:  # cut a torn last line before appending
                    fh.truncate(good)
        self._fh = path.open("ab", buffering=0)  # rows go straight to the descriptor

    def append(self, rows: Iterable[dict[str, Any]]) -> int:
        """Append the rows whose unit is not stored yet; flush and fsync. Returns how many.

        A failed write (e.g. ENOSPC, no space left) or an interrupt cuts the file back to
        its last complete row and raises; the batch's units are then not stored (a
        ``--resume`` runs them again).
        """
        lines = []
        units: set[int] = set()
        for row in rows:
            u = int(row["unit"])
            if u in self.done or u in units:
                continue
            units.add(u)
            lines.append(dumps_row(row) + "\n")
        if lines:
            fd = self._fh.fileno()
            end = os.fstat(fd).st_size
            try:
                view = memoryview("".join(lines).encode("utf-8"))
                while view:
                    view = view[os.write(fd, view) :]
                os.fsync(fd)
            except BaseException as exc:
                with contextlib.suppress(OSError):
                    os.ftruncate(fd, end)
                if isinstance(exc, OSError):
                    raise OSError(exc.errno, exc.strerror, str(self._fh.name)) from None
                raise
            self.done |= units
        return len(lines)

    def close(self) -> None:
        """Close the results file and release the directory lock (idempotent)."""
        fh = getattr(self, "_fh", None)
        if fh is not None and not fh.closed:
            fh.close()
        if not self._lock.closed:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class StoredRow:
    """One complete row of ``results.jsonl`` and where it is in the file.

    Attributes
    ----------
    offset, size
        Byte offset of the line and its length, newline included.
    unit
        The row's unit (``int(row["unit"])``).
    row
        The row as parsed.
    """

    offset: int
    size: int
    unit: int
    row: dict[str, Any]


def read_rows(path: Path, strict: bool = False) -> Iterator[StoredRow]:
    """The complete rows of a results file (``results.jsonl``), in file order.

    The one reader of the file. Every complete row is given, a unit stored twice included;
    reading stops at the first line that is not a complete row: one without its newline
    (torn by a kill mid-write) or not a JSON object with an integer ``unit``. Only the last
    line may be such a line (rows are only appended, see the module docstring).

    Parameters
    ----------
    path
        The results file.
    strict
        Check that nothing but whitespace follows the line reading stopped at.

    Yields
    ------
    StoredRow
        Each complete row with its byte offset and size; the bytes of complete rows end at
        the last one's ``offset + size``.

    Raises
    ------
    FTCError
        With ``strict``, when a line that is not a result row is followed by more rows
        (the file is corrupted, not torn).
    """
    with path.open("rb") as fh:
        pos = 0
        for lineno, raw in enumerate(fh, start=1):
            stored = _complete_row(raw, pos)
            if stored is None:
                if strict and any(chunk.strip() for chunk in iter(lambda: fh.read(1 << 20), b"")):
                    raise FTCError(f"{path}: line {lineno} is not a result row (file corrupted)")
                return
            yield stored
            pos += len(raw)


def _complete_row(raw: bytes, offset: int) -> StoredRow | None:
    """The row on the line ``raw`` (newline included) at ``offset``, or None when the line
    is torn (no newline) or not a JSON object with an integer ``unit``."""
    if not raw.endswith(b"\n"):
        return None
    try:
        row = json.loads(raw)
        unit = int(row["unit"])
    except (ValueError, KeyError, TypeError, OverflowError):  # OverflowError: "unit": Infinity
        return None
    return StoredRow(offset, len(raw), unit, row)


def iter_rows(out: Path) -> Iterator[dict[str, Any]]:
    """The complete rows of ``out/results.jsonl``, first occurrence of each unit, in file
    order (a torn last line is skipped; :func:`read_rows`)."""
    path = Path(out) / RESULTS
    if not path.exists():
        return
    seen: set[int] = set()
    for stored in read_rows(path):
        if stored.unit not in seen:
            seen.add(stored.unit)
            yield stored.row


def load_manifest(path: Path) -> dict[str, Any] | None:
    """The campaign manifest in the file ``path`` (``campaign.json``), the one reader of it.

    Returns
    -------
    dict or None
        The manifest, a JSON object with a ``fingerprint``; None when the file cannot be
        read or is not such an object.
    """
    return read_json_object(path, "fingerprint")


def read_manifest(out: Path) -> dict[str, Any]:
    """The manifest of the campaign in ``out`` (:func:`load_manifest`).

    Raises
    ------
    FTCError
        When ``out`` holds no manifest, or one that is not a campaign manifest.
    """
    path = Path(out) / MANIFEST
    if not path.exists():
        raise FTCError(f"{out} holds no campaign ({MANIFEST} missing)")
    manifest = load_manifest(path)
    if manifest is None:
        raise FTCError(f"{path} is not a campaign manifest")
    return manifest


_INT = ("unit", "batch", "sample", "seed")
_STR = ("gains", "family", "error")
_BOOL = ("passed", "diverged")
_BASE = ("unit", "batch", "sample", "gains", "seed", "family", "passed", "diverged",
         "diverged_at", "error")  # fmt: skip


def _flat(row: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {key: row.get(key) for key in _BASE}
    for group in ("factors", "plant", "metrics"):
        for k, v in (row.get(group) or {}).items():
            out[f"{group}.{k}"] = v
    for c in row.get("criteria") or []:
        out[f"pass.{c['criterion']}"] = c["passed"]
    return out


def _index(path: Path) -> tuple[dict[int, tuple[int, int]], list[str]]:
    """Byte offset and length of the first complete row of every unit, and the union of
    the flattened column names (in first-seen order). One pass, rows not kept."""
    where: dict[int, tuple[int, int]] = {}
    names: dict[str, None] = dict.fromkeys(_BASE)
    for stored in read_rows(path):
        if stored.unit not in where:
            where[stored.unit] = (stored.offset, stored.size)
            names.update(dict.fromkeys(_flat(stored.row)))
    return where, list(names)


def write_table(out: Path, rows_per_group: int = 1024) -> Path:
    """``results.parquet``: every row sorted by unit, nested fields flattened
    (``factors.<p>``, ``plant.<p>``, ``metrics.<m>``, ``pass.<criterion>``); NaN for a
    null number. Streamed: one pass indexes the rows, then row groups of
    ``rows_per_group`` units are read back in unit order and written, so memory does not
    grow with the campaign."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    src = Path(out) / RESULTS
    where, names = _index(src) if src.exists() else ({}, list(_BASE))

    def kind(name: str) -> pa.DataType:
        if name in _INT:
            return pa.int64()
        if name in _STR:
            return pa.string()
        if name in _BOOL or name.startswith("pass."):
            return pa.bool_()
        return pa.float64()

    schema = pa.schema([(n, kind(n)) for n in names])
    units = sorted(where)

    def write(tmp: Path) -> None:
        with pq.ParquetWriter(tmp, schema, compression="zstd") as w, src.open("rb") as fh:
            for start in range(0, len(units), rows_per_group):
                flat = []
                for u in units[start : start + rows_per_group]:
                    off, n = where[u]
                    fh.seek(off)
                    flat.append(_flat(json.loads(fh.read(n))))
                cols = {}
                for f in schema:
                    vals = [r.get(f.name) for r in flat]
                    if f.type == pa.float64():
                        vals = [math.nan if v is None else float(v) for v in vals]
                    cols[f.name] = pa.array(vals, type=f.type)
                w.write_table(pa.table(cols, schema=schema))

    path = Path(out) / TABLE
    atomic_write(path, write, verify=check_parquet(len(units)))
    return path
