"""Gains files: round trip, the printed configuration, and corrupted files refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ftc import FTCError
from ftc.cli import main
from ftc.control.gains import (
    MATRIX_SHAPES,
    gains_from_json,
    load_gains,
    max_abs_gains,
    paper_gains,
    save_gains,
)


def test_paper_gains_configuration():
    g = paper_gains()
    assert g.outputs == "full" and g.settings["model"] == "printed"
    np.testing.assert_array_equal(g.KI, np.ones((2, 1, 1)))  # K_I2 := K_I1, in H_int
    assert g.H_int.shape == (1, 4)
    assert max_abs_gains(g)["L"] == pytest.approx(24.3)
    assert load_gains("paper").name == "paper"


def test_round_trip(tmp_path):
    g = paper_gains()
    path = tmp_path / "sub" / "g.json"
    save_gains(g, path)
    h = load_gains(path)
    for key in MATRIX_SHAPES:
        np.testing.assert_array_equal(getattr(g, key), getattr(h, key))
    assert h.settings == g.settings and h.provenance == g.provenance
    assert not list(path.parent.glob(".*.tmp"))  # atomic write left nothing behind


def _write(tmp_path, data, name="bad.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.pop("KP"), "missing key 'KP'"),
        (lambda d: d["KP"][0][0].pop(), "'KP' is not a numeric array"),
        (
            lambda d: d.__setitem__("KP", [[r[:3] for r in v] for v in d["KP"]]),
            "'KP' has size 3 on axis 2",
        ),
        (lambda d: d.__setitem__("N", d["N"][0]), "'N' has 2 dimensions"),
        (lambda d: d["L"][1][0].__setitem__(0, float("nan")), "'L' contains a non-finite"),
        (lambda d: d.__setitem__("Phi", "x"), "'Phi' is not a numeric array"),
        (lambda d: d.__setitem__("sigma", -1.0), "'sigma'=-1.0 must be a positive"),
        (lambda d: d.__setitem__("bogus", 1), "unknown key 'bogus'"),
        (lambda d: d.__setitem__("provenance", [1, 2]), "'provenance' must be a JSON object"),
    ],
)
def test_corrupted_files_refused(tmp_path, mutate, message):
    data = paper_gains().to_json()
    mutate(data)
    path = _write(tmp_path, data)
    with pytest.raises(FTCError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_gains(path)


def test_not_json_and_missing_file(tmp_path):
    with pytest.raises(FTCError, match="not valid JSON"):
        load_gains(_write(tmp_path, "{nope"))
    with pytest.raises(FTCError, match="gains file not found"):
        load_gains(tmp_path / "none.json")
    with pytest.raises(FTCError, match="expected a JSON object"):
        gains_from_json([1, 2])


def test_cli_refuses_corrupted_file(tmp_path, capsys):
    data = paper_gains().to_json()
    data["KD"][0][0][0] = float("nan")
    path = _write(tmp_path, data)
    assert main(["certify", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'KD' contains a non-finite value" in err
