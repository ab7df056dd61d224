"""The campaign store's readers: ``results.jsonl`` (read_rows) and ``campaign.json``
(load_manifest), and the places that use them (ResultStore, iter_rows, owner_of).

The files are written byte by byte here, not by the store.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ftc import FTCError
from ftc.campaign.store import (
    MANIFEST,
    RESULTS,
    ResultStore,
    iter_rows,
    load_manifest,
    read_manifest,
    read_rows,
)
from ftc.files.outdir import owner_of

ROWS = [b'{"unit":0,"a":1}\n', b'{"unit":1,"a":2}\n', b'{"unit":0,"a":3}\n']


def write(path: Path, *lines: bytes) -> Path:
    path.write_bytes(b"".join(lines))
    return path


def test_read_rows_gives_every_complete_row_with_its_place(tmp_path: Path) -> None:
    path = write(tmp_path / RESULTS, *ROWS)
    got = list(read_rows(path))
    assert [(r.unit, r.row["a"]) for r in got] == [(0, 1), (1, 2), (0, 3)]  # duplicates too
    data = path.read_bytes()
    for r in got:
        assert json.loads(data[r.offset : r.offset + r.size]) == r.row
    assert got[-1].offset + got[-1].size == len(data)


@pytest.mark.parametrize(
    "tail",
    [
        b'{"unit":2',
        b'{"unit":2}',
        b"not json\n",
        b'{"no_unit":2}\n',
        b"[2]\n",
        b"\n",
        b"x\n \n",
        b'{"unit":Infinity}\n',
        b'{"unit":NaN}\n',
    ],
    ids=[
        "torn",
        "no-newline",
        "not-json",
        "no-unit",
        "not-object",
        "empty",
        "then-blank",
        "unit-inf",
        "unit-nan",
    ],
)
def test_a_bad_last_line_ends_the_rows(tmp_path: Path, tail: bytes) -> None:
    path = write(tmp_path / RESULTS, *ROWS[:2], tail)
    for strict in (False, True):
        assert [r.unit for r in read_rows(path, strict=strict)] == [0, 1]


def test_a_bad_line_before_more_rows_is_corruption_when_strict(tmp_path: Path) -> None:
    path = write(tmp_path / RESULTS, ROWS[0], b"garbage\n", ROWS[1])
    assert [r.unit for r in read_rows(path)] == [0]
    with pytest.raises(FTCError, match=r"line 2 is not a result row \(file corrupted\)"):
        list(read_rows(path, strict=True))


def test_iter_rows_keeps_the_first_row_of_each_unit(tmp_path: Path) -> None:
    write(tmp_path / RESULTS, *ROWS, b'{"unit":2')
    assert [r["a"] for r in iter_rows(tmp_path)] == [1, 2]
    assert list(iter_rows(tmp_path / "none")) == []


def open_store(out: Path) -> ResultStore:
    return ResultStore(out, "fp", {"fingerprint": "fp", "name": "t"}, resume=True)


def test_store_cuts_a_torn_last_line_and_refuses_a_corrupted_file(tmp_path: Path) -> None:
    write(tmp_path / MANIFEST, b'{"fingerprint": "fp", "name": "t"}')
    write(tmp_path / RESULTS, *ROWS, b'{"unit":5')
    with open_store(tmp_path) as store:
        assert store.done == {0, 1} and store.n_torn == 1
    assert (tmp_path / RESULTS).read_bytes() == b"".join(ROWS)
    with open_store(tmp_path) as store:
        assert store.n_torn == 0
    write(tmp_path / RESULTS, ROWS[0], b"garbage\n", ROWS[1])
    with pytest.raises(FTCError, match="line 2 is not a result row"):
        open_store(tmp_path)


@pytest.mark.parametrize(
    "text",
    ["[1]", '{"name": "x"}', "not json", '"fingerprint"', "null"],
    ids=["list", "no-fingerprint", "not-json", "string", "null"],
)
def test_a_file_that_is_not_a_manifest(tmp_path: Path, text: str) -> None:
    (tmp_path / MANIFEST).write_text(text)
    assert load_manifest(tmp_path / MANIFEST) is None
    with pytest.raises(FTCError, match="is not a campaign manifest; choose another --out"):
        open_store(tmp_path)
    with pytest.raises(FTCError, match="is not a campaign manifest"):
        read_manifest(tmp_path)
    owner = owner_of(tmp_path)  # not taken for a campaign's directory either
    assert owner is not None and owner.command is None


def test_a_manifest_is_read_the_same_everywhere(tmp_path: Path) -> None:
    assert load_manifest(tmp_path / MANIFEST) is None
    with pytest.raises(FTCError, match="holds no campaign"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST).write_text('{"fingerprint": "0123456789abcdef", "name": "c"}')
    assert read_manifest(tmp_path) == {"fingerprint": "0123456789abcdef", "name": "c"}
    owner = owner_of(tmp_path)
    assert owner is not None and owner.command == "campaign"
    assert owner.run == "0123456789abcdef"
    assert owner.label == "campaign c, fingerprint 0123456789ab"
