"""Read a Rerun recording back with rerun's own reader, without a viewer.

:func:`read_recording` decodes every chunk of an ``.rrd`` file through
``rerun.chunk.RrdReader`` into plain numpy data (:class:`Recording`);
:func:`recording_table` flattens it to ``{"<entity>/<series>": (t [s], values)}`` so that
it can be compared with the trajectory table a recording was made from; :func:`summarise`
and :func:`format_summary` give what ``ftc inspect`` prints.

What rerun-sdk 0.41's reader does (checked): ``RrdReader(path)`` raises ``ValueError`` for
a missing file and ``RuntimeError`` for a non-rrd, empty or truncated-mid-frame file; a
file cut at a frame boundary (a killed writer) has no footer, for which ``store()``
refuses and ``stream()`` still yields the flushed chunks. There is no ``rerun.dataframe``
in 0.41 and ``store().reader()`` needs datafusion, so chunks are decoded here from their
Arrow record batches.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections import defaultdict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from ftc import FTCError
from ftc.files.names import printable
from ftc.files.reading import regular_file
from ftc.sim.runsize import BASE_BYTES, fmt_bytes, memory_limit

#: Timeline that ftc recordings use (integer nanoseconds).
TIMELINE = "time"
#: Peak memory of decoding a recording, per byte of the file, with a margin over the measured
#: ratio (``docs/recording.md``).
DECODE_BYTES_PER_FILE_BYTE = 4
#: What a malformed file can make rerun's reader or the decoding below raise.
_DECODE_ERRORS = (
    RuntimeError,
    ValueError,
    OSError,
    KeyError,
    TypeError,
    IndexError,
    OverflowError,
    UnicodeDecodeError,
    pa.ArrowException,
)


def _is_panic(exc: BaseException) -> bool:
    """A Rust panic inside rerun (pyo3's ``PanicException``, a ``BaseException``)."""
    return type(exc).__name__ == "PanicException"


@dataclass
class Series:
    """One component of one entity over time.

    Attributes
    ----------
    entity
        Entity path.
    component
        Component column, e.g. ``"Scalars:scalars"`` or ``"Transform3D:quaternion"``.
    times_ns
        Time stamps (N,) [ns] on the ``time`` timeline, sorted.
    values
        Numeric values (N, w): one column per instance (series) for scalars, the four
        quaternion components (x, y, z, w) for rotations.
    names
        Names of the w instances (from ``SeriesLines:names``; ``["0", "1", ...]`` when
        the recording names none).
    """

    entity: str
    component: str
    times_ns: np.ndarray
    values: np.ndarray
    names: list[str] = field(default_factory=list)

    @property
    def times(self) -> np.ndarray:
        """Time stamps in seconds."""
        return self.times_ns / 1e9


@dataclass
class Recording:
    """The decoded content of an ``.rrd`` file.

    Attributes
    ----------
    path
        The file read.
    application_id, recording_id
        Identity of the (first) recording store in the file.
    complete
        Whether the file has its footer (False only with ``allow_incomplete``).
    chunks
        Number of chunks decoded.
    series
        Numeric temporal data: ``{(entity, component): Series}``.
    texts
        Temporal text data: ``{(entity, component): (times_ns, [str, ...])}``.
    static
        Static components: ``{entity: {component: python value}}``.
    blueprints
        Number of blueprint stores in the file.
    """

    path: Path
    application_id: str
    recording_id: str
    complete: bool
    chunks: int
    series: dict[tuple[str, str], Series]
    texts: dict[tuple[str, str], tuple[np.ndarray, list[str]]]
    static: dict[str, dict[str, Any]]
    blueprints: int = 0

    @property
    def name(self) -> str | None:
        """Recording name (``RecordingInfo:name``), if set."""
        v = self.static.get("/__properties", {}).get("RecordingInfo:name")
        return v[0] if isinstance(v, list) and v else None

    @property
    def entities(self) -> list[str]:
        """Every entity path holding data (properties excluded), sorted."""
        paths = {e for e, _ in self.series} | {e for e, _ in self.texts} | set(self.static)
        return sorted(p for p in paths if not p.startswith("/__properties"))

    def time_range(self) -> tuple[float, float] | None:
        """First and last time stamp [s] over all temporal data (None if there is none)."""
        stamps = [s.times_ns for s in self.series.values() if s.times_ns.size]
        stamps += [t for t, _ in self.texts.values() if t.size]
        if not stamps:
            return None
        return min(int(t[0]) for t in stamps) / 1e9, max(int(t[-1]) for t in stamps) / 1e9

    def events(self, entity: str = "/events") -> list[tuple[float, str, str]]:
        """``(t [s], level, text)`` of a text log entity."""
        times, texts = self.texts.get((entity, "TextLog:text"), (np.zeros(0, np.int64), []))
        _, levels = self.texts.get((entity, "TextLog:level"), (times, [""] * len(texts)))
        return [(int(t) / 1e9, lv, tx) for t, lv, tx in zip(times, levels, texts, strict=False)]


# --------------------------------------------------------------------------------------
# Decoding
# --------------------------------------------------------------------------------------


def check_decodable(path: Path) -> None:
    """Refuse, with one line, a path that is not a regular file or a recording too large to
    decode within :func:`ftc.sim.runsize.memory_limit` (before anything opens it)."""
    need = BASE_BYTES + DECODE_BYTES_PER_FILE_BYTE * regular_file(path, "recording").st_size
    if need > memory_limit():
        raise FTCError(
            f"{printable(path)}: decoding it would need about {fmt_bytes(need)} of memory, "
            f"more than the limit of {fmt_bytes(memory_limit())}"
        )


def _open(path: Path, allow_incomplete: bool) -> tuple[Any, Any, bool, int]:
    import rerun as rr

    shown = printable(path)
    check_decodable(path)
    with _decoding(f"{shown}: not a readable Rerun recording", "reader panic"):
        reader = rr.chunk.RrdReader(path)
        recordings = reader.recordings()
        n_bp = len(reader.blueprints())
    if not recordings:
        raise FTCError(f"{shown}: the file holds no recording")
    complete = True
    with _decoding(f"{shown}: unreadable recording", "reader panic"):
        try:
            reader.store(store=recordings[0])
        except _DECODE_ERRORS as exc:
            if "footer" not in str(exc).lower():
                raise
            complete = False
            if not allow_incomplete:
                raise FTCError(
                    f"{shown}: incomplete recording (no footer: the write was interrupted or "
                    "is still running); --allow-incomplete reads what was flushed"
                ) from None
    return reader, recordings[0], complete, n_bp


@contextlib.contextmanager
def _decoding(message: str, panic: str) -> Iterator[None]:
    """Run rerun's reader with its warnings silenced; its decoding errors become one line
    ``message (first line of the error)``, a panic of its Rust code ``message (panic)``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            yield
        except _DECODE_ERRORS as exc:
            raise FTCError(f"{message} ({_first_line(exc)})") from None
        except BaseException as exc:
            if _is_panic(exc):
                raise FTCError(f"{message} ({panic})") from None
            raise


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _numeric(arr: pa.Array) -> tuple[np.ndarray, np.ndarray] | None:
    """(row lengths, flat float values) of a list<number> or list<fixed_size_list<number>>."""
    if not pa.types.is_list(arr.type) and not pa.types.is_large_list(arr.type):
        return None
    item = arr.type.value_type
    width = 1
    if pa.types.is_fixed_size_list(item):
        width = item.list_size
        item = item.value_type
    if not (pa.types.is_floating(item) or pa.types.is_integer(item) or pa.types.is_boolean(item)):
        return None
    lengths = arr.value_lengths().fill_null(0).to_numpy(zero_copy_only=False) * width
    flat = arr.flatten()
    if width > 1:
        flat = flat.flatten()
    return lengths.astype(np.int64), flat.to_numpy(zero_copy_only=False).astype(np.float64)


def _texts(arr: pa.Array) -> list[str] | None:
    if not pa.types.is_list(arr.type):
        return None
    if not (
        pa.types.is_string(arr.type.value_type) or pa.types.is_large_string(arr.type.value_type)
    ):
        return None
    return [" ".join(v) if v else "" for v in arr.to_pylist()]


def _to_rows(lengths: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """(N, w) array from per-row lengths; rows shorter than the widest are NaN-padded."""
    n = lengths.size
    w = int(lengths.max()) if n else 0
    if n and (lengths == w).all():
        return flat.reshape(n, w)
    out = np.full((n, w), np.nan)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    for i in range(n):
        out[i, : lengths[i]] = flat[starts[i] : starts[i] + lengths[i]]
    return out


def read_recording(path: str | Path, *, allow_incomplete: bool = False) -> Recording:
    """Decode an ``.rrd`` file with rerun's reader.

    Parameters
    ----------
    path
        The recording.
    allow_incomplete
        Read a file without footer (an interrupted write) as far as it was flushed.

    Returns
    -------
    Recording

    Raises
    ------
    FTCError
        Missing file, not an rrd, truncated inside a frame, no recording in it, or (unless
        ``allow_incomplete``) no footer. The message is one line.
    """
    path = Path(path)
    reader, store, complete, n_bp = _open(path, allow_incomplete)
    pieces: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = defaultdict(
        list
    )
    text_pieces: dict[tuple[str, str], list[tuple[np.ndarray, list[str]]]] = defaultdict(list)
    static: dict[str, dict[str, Any]] = defaultdict(dict)
    n_chunks = 0
    with _decoding(f"{printable(path)}: cannot decode the recording", "panic"):
        for chunk in reader.stream(store=store):
            n_chunks += 1
            _decode_chunk(chunk, pieces, text_pieces, static)
        series, texts = _assemble(pieces, text_pieces, static)
    return Recording(
        path=path,
        application_id=store.application_id,
        recording_id=store.recording_id,
        complete=complete,
        chunks=n_chunks,
        series=series,
        texts=texts,
        static=dict(static),
        blueprints=n_bp,
    )


def _assemble(
    pieces: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray, np.ndarray]]],
    text_pieces: dict[tuple[str, str], list[tuple[np.ndarray, list[str]]]],
    static: dict[str, dict[str, Any]],
) -> tuple[dict[tuple[str, str], Series], dict[tuple[str, str], tuple[np.ndarray, list[str]]]]:
    """The decoded pieces as time-sorted series and texts."""
    series: dict[tuple[str, str], Series] = {}
    for key, parts in pieces.items():
        times = np.concatenate([p[0] for p in parts])
        lengths = np.concatenate([p[1] for p in parts])
        flat = np.concatenate([p[2] for p in parts])
        values = _to_rows(lengths, flat)
        order = np.argsort(times, kind="stable")
        names = static.get(key[0], {}).get("SeriesLines:names")
        if not (isinstance(names, list) and len(names) == values.shape[1]):
            names = [str(i) for i in range(values.shape[1])]
        series[key] = Series(key[0], key[1], times[order], values[order], list(names))
    texts: dict[tuple[str, str], tuple[np.ndarray, list[str]]] = {}
    for key, tparts in text_pieces.items():
        times = np.concatenate([p[0] for p in tparts])
        vals = [v for p in tparts for v in p[1]]
        order = np.argsort(times, kind="stable")
        texts[key] = (times[order], [vals[i] for i in order])
    return series, texts


def _decode_chunk(
    chunk: Any,
    pieces: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray, np.ndarray]]],
    text_pieces: dict[tuple[str, str], list[tuple[np.ndarray, list[str]]]],
    static: dict[str, dict[str, Any]],
) -> None:
    rb = chunk.to_record_batch()
    entity = chunk.entity_path
    kinds = {f.name: (f.metadata or {}).get(b"rerun:kind", b"").decode() for f in rb.schema}
    data_cols = [n for n, k in kinds.items() if k == "data"]
    if chunk.is_static:
        for name in data_cols:
            arr = rb.column(name)
            value = arr.to_pylist()[-1] if len(arr) else None
            static[entity][name] = value
        return
    if TIMELINE not in rb.schema.names:
        return
    tcol = rb.column(TIMELINE)
    times = tcol.cast(pa.int64()).to_numpy(zero_copy_only=False)
    for name in data_cols:
        arr = rb.column(name)
        valid = arr.is_valid().to_numpy(zero_copy_only=False)
        num = _numeric(arr)
        if num is not None:
            lengths, flat = num
            if not valid.all():  # rows where this component was not logged
                keep_rows = np.repeat(valid, lengths)
                lengths, flat = lengths[valid], flat[keep_rows]
            pieces[(entity, name)].append((times[valid], lengths, flat))
            continue
        txt = _texts(arr)
        if txt is not None:
            text_pieces[(entity, name)].append(
                (times[valid], [t for t, v in zip(txt, valid, strict=True) if v])
            )


# --------------------------------------------------------------------------------------
# Tables and summaries
# --------------------------------------------------------------------------------------


def quaternion_angle(q_xyzw: np.ndarray, axis: Iterable[float] = (0.0, 1.0, 0.0)) -> np.ndarray:
    """Rotation angle [rad] about ``axis`` of quaternions (N, 4) (x, y, z, w), in (-pi, pi]."""
    ax = np.asarray(list(axis), dtype=float)
    s = q_xyzw[:, :3] @ ax
    return 2.0 * np.arctan2(s, q_xyzw[:, 3])


def series_key(name: str) -> str:
    """A series' name without its unit: ``"plant [rad]"`` -> ``"plant"``."""
    head, sep, tail = name.rpartition(" [")
    return head if sep and tail.endswith("]") else name


def recording_table(rec: Recording) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Flat view: ``"<entity>/<series>"`` -> (times [s], values (N,)).

    Scalar entities give one entry per series, named without its unit (e.g.
    ``"/states/theta_l/plant"`` for the series ``plant [rad]``); a rotation entity gives
    ``"<entity>/angle"``: the angle about +y recovered from the stored (float32)
    quaternion.
    """
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for (entity, comp), s in sorted(rec.series.items()):
        if comp == "Scalars:scalars":
            for i, name in enumerate(s.names):
                out[f"{entity}/{series_key(name)}"] = (s.times, s.values[:, i])
        elif comp == "Transform3D:quaternion" and s.values.shape[1] == 4:
            out[f"{entity}/angle"] = (s.times, quaternion_angle(s.values))
        else:
            for i in range(s.values.shape[1]):
                out[f"{entity}/{comp}[{i}]"] = (s.times, s.values[:, i])
    return out


def _stat(v: np.ndarray) -> dict[str, Any]:
    f = v[np.isfinite(v)]
    if f.size == 0:
        return {"count": int(v.size), "finite": 0, "min": None, "max": None, "mean": None}
    return {
        "count": int(v.size),
        "finite": int(f.size),
        "min": float(f.min()),
        "max": float(f.max()),
        "mean": float(f.mean()),
    }


def summarise(rec: Recording) -> dict[str, Any]:
    """JSON-ready summary: identity, time range, per-series statistics, statics, events."""
    tr = rec.time_range()
    table = recording_table(rec)
    size = rec.path.stat().st_size if rec.path.exists() else None
    stamps = {s.times_ns.size for s in rec.series.values()}
    return {
        "file": str(rec.path),
        "bytes": size,
        "application_id": rec.application_id,
        "recording_id": rec.recording_id,
        "name": rec.name,
        "complete": rec.complete,
        "chunks": rec.chunks,
        "blueprint": rec.blueprints > 0,
        "timeline": TIMELINE,
        "time_range": list(tr) if tr else None,
        "max_rows": max(stamps) if stamps else 0,
        "entities": rec.entities,
        "series": {k: _stat(v) for k, (_, v) in table.items()},
        "written_by": {
            k: v[0] if isinstance(v, list) and v else v
            for k, v in rec.static.get("/__properties/ftc", {}).items()
        },
        "static": {
            e: sorted(comps)
            for e, comps in sorted(rec.static.items())
            if not e.startswith("/__properties")
        },
        "events": [list(e) for e in rec.events()],
    }


def _fmt(v: float | None) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.6g}"


def format_summary(summary: dict[str, Any]) -> str:
    """Human-readable text of :func:`summarise`."""
    s = summary
    lines = [
        f"{s['file']}: recording {s['name'] or '(unnamed)'!s} "
        f"(application {s['application_id']}, id {s['recording_id']})",
        f"  {s['bytes']} bytes, {s['chunks']} chunks, "
        f"{'complete' if s['complete'] else 'INCOMPLETE (no footer)'}"
        f"{', with blueprint' if s['blueprint'] else ''}",
    ]
    w = s.get("written_by") or {}
    if w:
        lines.append(
            f"  written by ftc {w.get('ftc', '?')} with rerun-sdk {w.get('rerun_sdk', '?')}; "
            f"view it with that viewer: pip install '{w.get('viewer', '?')}' && rerun FILE"
        )
    every = str(w.get("every", "1"))
    if every.isdigit() and int(every) > 1:
        lines.append(
            f"  viewing recording: every {every}th row (and the last) of the "
            f"{w.get('table_rows', '?')}-row trajectory; the .parquet table holds every row "
            "(ftc validate --full-rate-recordings records them all)"
        )
    if s["time_range"]:
        t0, t1 = s["time_range"]
        lines.append(f"  timeline '{s['timeline']}': {t0:.9g} .. {t1:.9g} s, up to "
                     f"{s['max_rows']} rows per entity")  # fmt: skip
    else:
        lines.append("  no temporal data")
    lines.append(f"  entities ({len(s['entities'])}):")
    width = max([len(k) for k in s["series"]] + [10])
    lines.append(f"    {'series'.ljust(width)} {'count':>7} {'min':>13} {'max':>13} {'mean':>13}")
    for key, st in s["series"].items():
        nan = "" if st["finite"] == st["count"] else f"  ({st['count'] - st['finite']} non-finite)"
        lines.append(
            f"    {key.ljust(width)} {st['count']:>7} {_fmt(st['min']):>13} "
            f"{_fmt(st['max']):>13} {_fmt(st['mean']):>13}{nan}"
        )
    statics = {  # entities that only name their series are listed with the series
        e: c for e, c in s["static"].items() if {x.split(":")[0] for x in c} != {"SeriesLines"}
    }
    if statics:
        lines.append("  static:")
        for e, comps in statics.items():
            kinds = sorted({c.split(":")[0] for c in comps})
            lines.append(f"    {e}  ({', '.join(kinds)})")
    lines.append(f"  events ({len(s['events'])}):")
    for t, lv, text in s["events"]:
        lines.append(f"    {t:12.6f} s  {lv:<5} {text}")
    return "\n".join(lines)
