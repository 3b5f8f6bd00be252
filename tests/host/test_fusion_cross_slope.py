"""Cross slope without a camera: the IR's cross-slope error Δy·tan φT ([WL] Eq. 4) against the simulator's ray-cast,
and the fusion's cross-slope state c, observed by the mean body roll, taking it off an IR-only wheel
(host/fusion/README.md, "Model")."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from host.fusion.geometry import IrGeometry, slope_error_mm
from host.fusion.replay import replay

# left side up (φT > 0) from the start, so the whole short run is on the cross slope
CROSS = """
name = "fusion-cross"
duration_s = 9
[rover]
mcus = 1
[[section]]
name = "cross"
length_m = 1.2
soil = "SSC-3"
cross_slope_deg = 5
"""


@pytest.fixture(scope="module")
def cross_run(tmp_path_factory) -> Path:
    from hil_sim.runner import SimOptions
    from tests.conftest import run_scenario_text

    return run_scenario_text(tmp_path_factory.mktemp("cross"), CROSS, 9.0, SimOptions(), mcap=False)


def _load(run: Path) -> tuple[list[dict], dict[int, dict]]:
    msgs = [json.loads(line) for line in (run / "messages.jsonl").read_text().splitlines() if line]
    with open(run / "truth.csv") as f:
        truth = {int(r["mcu_time_us"]): r for r in csv.DictReader(f) if int(r["node_id"]) == 1}
    return msgs, truth


def _states(msgs: list[dict], t_min_us: float = 3e6) -> list[dict]:
    return [m for m in msgs if m.get("msg") == "STATE" and m["mcu_time_us"] >= t_min_us]


def test_eq4_cross_slope_term_matches_the_simulators_ray_cast(cross_run):
    msgs, truth = _load(cross_run)
    raw, corrected = [], []
    for m in _states(msgs):
        r = truth[m["mcu_time_us"]]
        if m["fault_flags"] or abs(float(r["terrain_roll_rad"]) - math.radians(5)) > 1e-6:
            continue
        e = m["ir_sinkage_mm"] - float(r["sinkage_mm"])
        c = slope_error_mm(IrGeometry(), m["theta_w_rad"], m["roll_rad"], m["pitch_rad"], m["ir_distance_mm"],
                           float(r["terrain_pitch_rad"]), float(r["terrain_roll_rad"]))
        raw.append(e)
        corrected.append(e - c)
    raw, corrected = np.array(raw), np.array(corrected)
    assert len(raw) > 200
    # the IR reads deeper on a left-side-up slope: its spot (yw = +100 mm, left of the foot) sees higher ground,
    # by yw·tan 5° = 8.7 mm
    assert 7.0 < raw.mean() < 10.0, raw.mean()
    assert abs(corrected.mean()) < 1.0, corrected.mean()


def test_ir_only_fusion_takes_the_cross_slope_error_off(cross_run):
    msgs, truth = _load(cross_run)
    steps, _, filters = replay(msgs)  # no camera: b is unobservable, c only from the body roll
    fused = {s["mcu_time_us"]: s for s in steps}
    e_ir, e_f, roll_state = [], [], []
    for m in _states(msgs):
        z = float(truth[m["mcu_time_us"]]["sinkage_mm"])
        e_ir.append(m["ir_sinkage_mm"] - z)
        e_f.append(fused[m["mcu_time_us"]]["sinkage_mm"] - z)
        roll_state.append(fused[m["mcu_time_us"]]["terrain_roll_deg"])
    e_ir, e_f = np.array(e_ir), np.array(e_f)
    assert e_ir.mean() > 6.0  # the error is there
    assert abs(e_f.mean()) < 1.5, f"fused bias {e_f.mean():+.2f} mm (IR {e_ir.mean():+.2f})"
    assert np.sqrt(np.mean(e_f ** 2)) < 0.4 * np.sqrt(np.mean(e_ir ** 2))
    assert abs(np.mean(roll_state[-100:]) - 5.0) < 1.0, np.mean(roll_state[-100:])
    assert filters[1].stats()["vision_applied"] == 0
