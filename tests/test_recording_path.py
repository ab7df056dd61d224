"""One recording path for validate and campaigns: a decimated campaign case is recorded
as ``ftc validate`` would record it (no shadow-model statistic from a decimated input).

The reference is physics, not the code: at the nominal plant the T-S model of the plant's
own parameters reproduces MuJoCo's RK4 trajectory to round-off, which a full-rate
``ftc validate`` run of the same scenario measures (shadow max below 1e-9 rad). A
recording that reports a larger shadow divergence for the decimated case is wrong.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ftc.cli import main
from ftc.io.recording_reader import read_recording, recording_table
from ftc.resources import VALIDATION_DIR

BASE = VALIDATION_DIR / "paper" / "c_fault_ftc_design.toml"

CAMPAIGN = f"""\
name = "decimated"
base = "{BASE}"
samples = 2
seed = 3
batch_size = 2
gains = ["design"]

[override]
duration = 2.0
record_every = 10
metrics = {{ window_start = 0.5 }}
fault = []

[[parameters]]
name = "k"
kind = "grid"
values = [1.0]

[[criteria]]
metric = "track_rms.theta_l"
max = 1.0

[record]
worst = 1
metric = "track_rms.theta_l"
"""

SCENARIO = """\
name = "full_rate"
description = "the campaign's case at full rate"
duration = 2.0
dt = 0.001
seed = 1

[controller]
gains = "design"
observer = "corrected"
derivative = "model"

[disturbance]
type = "gaussian"
std = 1.0
period = 0.01

[metrics]
window_start = 0.5

[[criteria]]
metric = "track_rms.theta_l"
max = 1.0
"""


def test_decimated_campaign_case_has_no_false_mismatch(tmp_path: Path) -> None:
    # the truth at this plant: full-rate validate measures round-off-level mismatch
    (tmp_path / "full_rate.toml").write_text(SCENARIO)
    out_v = tmp_path / "validate"
    args = ["validate", str(tmp_path / "full_rate.toml"), "--out", str(out_v), "--no-figures"]
    assert main(args) == 0
    report = json.loads((out_v / "report.json").read_text())
    truth = report["runs"][0]["metrics"]["mismatch.shadow_max.theta_l"]
    assert truth < 1e-9

    (tmp_path / "c.toml").write_text(CAMPAIGN)
    out_c = tmp_path / "campaign"
    assert main(["campaign", str(tmp_path / "c.toml"), "--out", str(out_c), "--workers", "1"]) in (
        0,
        1,
    )
    summary = json.loads((out_c / "summary.json").read_text())
    (case,) = summary["recorded"]
    assert case["recording"], case
    rec = read_recording(out_c / case["recording"])
    table = recording_table(rec)
    shadow = [v for key, (_, v) in table.items() if key.startswith("/mismatch")]
    # validate skips the statistic for a decimated trajectory; so must the campaign
    assert all(np.nanmax(np.abs(v)) <= 1e-9 for v in shadow), "false mismatch recorded"
    info = json.dumps(rec.static.get("/run/info"), default=str)
    assert "decimated (record_every = 10)" in info
