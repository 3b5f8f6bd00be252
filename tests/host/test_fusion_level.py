"""The level calibration (host/fusion/level.py): measured from a run on level ground it is the IMU's attitude error
(the simulator's firmware attitude minus its truth); applied, the cross-slope state reads the level terrain, the
sinkage is unchanged; a bad LEVEL.json or a run that is not level is refused with the reason."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from host.cli import main as cli
from host.fusion.level import LevelCalibration, LevelFileError, measure
from host.fusion.replay import replay

LEVEL = """
name = "level-bed"
duration_s = 14
[rover]
mcus = 2
[[section]]
name = "level"
length_m = 1.6
soil = "SSC-3"
"""


@pytest.fixture(scope="module")
def level_run(tmp_path_factory) -> Path:
    from hil_sim.runner import SimOptions
    from tests.conftest import run_scenario_text

    return run_scenario_text(tmp_path_factory.mktemp("level"), LEVEL, 14.0, SimOptions(seed=0), mcap=False)


def _load(run: Path) -> tuple[list[dict], dict[tuple[int, int], dict]]:
    msgs = [json.loads(x) for x in (run / "messages.jsonl").read_text().splitlines() if x.strip()]
    with open(run / "truth.csv") as f:
        truth = {(int(r["node_id"]), int(r["mcu_time_us"])): r for r in csv.DictReader(f)}
    return msgs, truth


def test_level_offset_is_the_imus_attitude_error_and_the_cross_slope_state_reads_level(level_run, tmp_path):
    msgs, truth = _load(level_run)
    out = tmp_path / "LEVEL.json"
    assert cli(["fusion", "level", str(level_run), "--out", str(out)]) == 0
    cal = LevelCalibration.load(out)
    assert sorted(cal.nodes) == [1, 2]
    plain = replay(msgs)[0]
    levelled = replay(msgs, level=cal)[0]
    for node in (1, 2):
        st = [m for m in msgs if m.get("msg") == "STATE" and m.get("node") == node and m["mcu_time_us"] >= 2e6]
        # the firmware's attitude error against the simulator's truth, over the same frames
        err_roll = np.mean([m["roll_rad"] - float(truth[(node, m["mcu_time_us"])]["roll_rad"]) for m in st])
        err_pitch = np.mean([m["pitch_rad"] - float(truth[(node, m["mcu_time_us"])]["pitch_rad"]) for m in st])
        off = cal.offset(node)
        # within the body's own mean attitude on level ground (the world's roll averages about -0.06°)
        assert abs(math.degrees(off.roll_rad - err_roll)) < 0.12, (node, math.degrees(off.roll_rad), err_roll)
        assert abs(math.degrees(off.pitch_rad - err_pitch)) < 0.15, (node, math.degrees(off.pitch_rad), err_pitch)

        # the terrain is level: with the offset taken off, the cross-slope state reads ~0, without it δφ
        roll_l = _late_mean(levelled, node, "terrain_roll_deg")
        assert abs(roll_l) < 0.1 + abs(_late_mean(plain, node, "terrain_roll_deg")) / 2
        assert abs(roll_l) < 0.2
        # and the sinkage does not change (the same δ is in the firmware's Eq. 3, added back in the IR model)
        assert abs(_rms(levelled, node, truth) - _rms(plain, node, truth)) < 0.1


def _late_mean(steps: list[dict], node: int, key: str) -> float:
    return float(np.mean([s[key] for s in steps if s["node"] == node and s["mcu_time_us"] >= 6e6]))


def _rms(steps: list[dict], node: int, truth: dict) -> float:
    e = [s["sinkage_mm"] - float(truth[(node, s["mcu_time_us"])]["sinkage_mm"]) for s in steps
         if s["node"] == node and s["mcu_time_us"] >= 2e6]
    return float(np.sqrt(np.mean(np.square(e))))


def test_a_run_that_is_not_level_ground_is_refused(tmp_path, capsys):
    rows = []
    for k in range(700):  # 14 s of frames, the pitch rising 4° over the run: a slope, not level ground
        rows.append({"msg": "STATE", "node": 1, "mcu_time_us": k * 20_000, "fault_flags": 0,
                     "pitch_rad": math.radians(4.0 * k / 700), "roll_rad": 0.0})
    with pytest.raises(ValueError, match="not level"):
        measure(rows)
    with pytest.raises(ValueError, match="stance cycles"):
        measure(rows[:300])
    with pytest.raises(ValueError, match="beyond"):
        measure([dict(r, pitch_rad=math.radians(4.0)) for r in rows])
    run = tmp_path / "run"
    run.mkdir()
    (run / "messages.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert cli(["fusion", "level", str(run), "--out", str(tmp_path / "L.json")]) == 2
    assert "not level" in capsys.readouterr().err and not (tmp_path / "L.json").exists()


@pytest.mark.parametrize(("text", "reason"), [
    ("{", "not JSON"),
    ('{"format": "other", "nodes": {"1": {"pitch_deg": 0, "roll_deg": 0}}}', "not a level calibration"),
    ('{"format": "wheelsink-level/1", "nodes": {}}', "non-empty"),
    ('{"format": "wheelsink-level/1", "nodes": {"x": {"pitch_deg": 0, "roll_deg": 0}}}', "not an MCU node"),
    ('{"format": "wheelsink-level/1", "nodes": {"1": {"pitch_deg": "0", "roll_deg": 0}}}', "finite number"),
    ('{"format": "wheelsink-level/1", "nodes": {"1": {"pitch_deg": NaN, "roll_deg": 0}}}', "finite number"),
    ('{"format": "wheelsink-level/1", "nodes": {"1": {"pitch_deg": 0, "roll_deg": 7.5}}}', "beyond"),
])
def test_a_malformed_level_file_is_refused_with_the_reason(tmp_path, text, reason):
    p = tmp_path / "LEVEL.json"
    p.write_text(text)
    with pytest.raises(LevelFileError, match=reason):
        LevelCalibration.load(p)


def test_run_and_daemon_refuse_a_bad_level_file_at_start(tmp_path, capsys):
    bad = tmp_path / "LEVEL.json"
    bad.write_text('{"format": "wheelsink-level/1", "nodes": {"1": {"pitch_deg": 0}}}')
    assert cli(["run", "--scenario", "flat", "--duration", "1", "--out", str(tmp_path / "r"), "--level", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "roll_deg must be a finite number" in err and "Traceback" not in err
    assert not (tmp_path / "r" / "messages.jsonl").exists()
    assert cli(["daemon", "--serial", "/dev/null", "--level", str(tmp_path / "missing.json")]) == 2
    assert "cannot read" in capsys.readouterr().err
