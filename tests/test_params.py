"""Physical parameters: Table 1 defaults, TOML loading, overrides and validation."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from paper_reference import TABLE_1

from ftc import FTCError
from ftc.model.params import Params, load_params, params_from_mapping, read_toml


def write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_defaults_are_table_1() -> None:
    assert Params().to_dict() == TABLE_1
    assert Params().mgh == pytest.approx(2.04e-1 * 9.81 * 1.55e-2, rel=1e-15)


def test_no_file_gives_table_1() -> None:
    assert load_params(None) == Params()


def test_top_level_keys_override_only_the_named_fields(tmp_path: Path) -> None:
    p = load_params(write(tmp_path, "m = 0.2448\nk = 9e-2\n"))
    assert p.m == 0.2448 and p.k == 0.09
    assert {k: v for k, v in p.to_dict().items() if k not in ("m", "k")} == {
        k: v for k, v in TABLE_1.items() if k not in ("m", "k")
    }


def test_params_table(tmp_path: Path) -> None:
    p = load_params(write(tmp_path, "# comment\n[params]\nJm = 4e-3\nBv = 0\n"))
    assert p.Jm == 4e-3 and p.Bv == 0.0 and p.Jl == TABLE_1["Jl"]


def test_integer_values_become_floats(tmp_path: Path) -> None:
    p = load_params(write(tmp_path, "g = 10\n"))
    assert p.g == 10.0 and isinstance(p.g, float)


def test_with_overrides_and_scaled() -> None:
    p = Params().with_overrides({"m": 0.3})
    assert p.m == 0.3 and p.Jm == TABLE_1["Jm"]
    q = Params().scaled({"m": 1.2, "k": 0.5})
    assert q.m == pytest.approx(1.2 * TABLE_1["m"], rel=1e-15)
    assert q.k == pytest.approx(0.5 * TABLE_1["k"], rel=1e-15)
    assert params_from_mapping({"h": 0.02}, base=q).m == q.m


def test_params_are_frozen() -> None:
    with pytest.raises(AttributeError):
        Params().m = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        ("Jmm = 3e-3\n", ["unknown parameter 'Jmm'", "Jm, Jl"]),
        ("Jm = -3.7e-3\n", ["Jm", "-0.0037", "> 0"]),
        ("Jl = 0\n", ["Jl", "> 0"]),
        ("k = -1\n", ["k", "> 0"]),
        ("m = -0.1\n", ["m", ">= 0"]),
        ("Jm = nan\n", ["Jm", "nan", "not finite"]),
        ("k = inf\n", ["k", "inf", "not finite"]),
        ("k = -inf\n", ["k", "not finite"]),
        ('Jm = "3e-3"\n', ["Jm", "not a number"]),
        ("Jm = true\n", ["Jm", "not a number"]),
        ("Jm = [1, 2]\n", ["Jm", "not a number"]),
        ("[other]\nJm = 1\n", ["unknown parameter 'other'"]),
        ("params = 3\n", ["'params' must be a table"]),
        ("Jm = 1\n[params]\nk = 1\n", ["unexpected top-level key 'Jm'"]),
        ("Jl = 1e-5\n", ["Jl", "must exceed m*h^2"]),
    ],
)
def test_bad_values_name_the_field_and_the_file(
    tmp_path: Path, text: str, fragments: list[str]
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(FTCError) as err:
        load_params(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert str(path) in msg
    for frag in fragments:
        assert frag in msg


def test_validation_also_guards_direct_construction() -> None:
    with pytest.raises(FTCError, match="Jm"):
        Params(Jm=float("nan"))
    with pytest.raises(FTCError, match="Jl"):
        Params(Jl=-1.0)
    with pytest.raises(FTCError, match="unknown parameter 'mass'"):
        Params().with_overrides({"mass": 1.0})
    with pytest.raises(FTCError, match="not a number"):
        Params().scaled({"m": "2"})


def test_zero_is_allowed_where_physics_allows_it() -> None:
    p = Params(Bv=0.0, g=0.0, h=0.0, m=0.0)
    assert p.mgh == 0.0


def test_malformed_toml(tmp_path: Path) -> None:
    path = write(tmp_path, "Jm = = 3\n")
    with pytest.raises(FTCError, match="malformed TOML") as err:
        load_params(path)
    assert "\n" not in str(err.value)


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(FTCError, match="file not found"):
        load_params(tmp_path / "nope.toml")
    with pytest.raises(FTCError, match="cannot read"):
        read_toml(tmp_path)


def test_toml_nan_literal_is_a_float_nan(tmp_path: Path) -> None:
    # The reason NaN must be checked explicitly: TOML itself has the literal.
    data = read_toml(write(tmp_path, "x = nan\n"))
    assert isinstance(data["x"], float) and math.isnan(data["x"])
