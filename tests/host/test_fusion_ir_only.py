"""IR-only fusion (no camera) against the simulator's truth: without vision the IR bias b is not observable
apart from ζ, so it must stay at its prior (0) and the fused level on the IR's, less the plane-slope terms the
attitude observes (host/fusion/README.md, "Model")."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from host.fusion.replay import replay


def test_ir_only_fused_level_stays_on_the_ir_and_is_no_worse(tmp_path: Path, posix_fw) -> None:
    from hil_sim.runner import SimOptions
    from hil_sim.tools.run import run_scenario

    # flat ground, two wheels, no camera: firm then SSC-2 (one soil change)
    out = tmp_path / "run"
    run_scenario("soil-tour", out, 25.0, SimOptions(), mcap=False)
    msgs = [json.loads(line) for line in (out / "messages.jsonl").read_text().splitlines() if line]
    with open(out / "truth.csv") as f:
        truth = {(int(r["node_id"]), int(r["mcu_time_us"])): float(r["sinkage_mm"]) for r in csv.DictReader(f)}
    steps, _, filters = replay(msgs)
    assert sorted(filters) == [1, 2]
    fused = {(s["node"], s["mcu_time_us"]): s["sinkage_mm"] for s in steps}
    bias_state = {(s["node"], s["mcu_time_us"]): s["ir_bias_mm"] for s in steps}
    for node in (1, 2):
        e_ir, e_f, b = [], [], []
        for m in msgs:
            if m.get("msg") != "STATE" or (m.get("node") or 1) != node or m["mcu_time_us"] < 2e6:
                continue  # scored after 2 s, as `wheelsink score` does
            key = (node, m["mcu_time_us"])
            e_ir.append(m["ir_sinkage_mm"] - truth[key])
            e_f.append(fused[key] - truth[key])
            b.append(bias_state[key])
        e_ir, e_f = np.array(e_ir), np.array(e_f)
        assert len(e_f) > 1000
        # nothing leaks into b (a b-free start prior once put ~1 mm there; fus3)
        assert abs(np.mean(b)) <= 0.3, f"node {node}: mean IR bias state {np.mean(b):+.2f} mm"
        # and the level is no worse than the IR's (on flat ground the slope states only carry the IMU's level error,
        # which the firmware's Eq. 3 puts into the IR too: ζ_IR errs by Δx·δψ + Δy·δφ)
        assert abs(e_f.mean()) <= abs(e_ir.mean()) + 0.3, \
            f"node {node}: fused bias {e_f.mean():+.2f} vs IR {e_ir.mean():+.2f} mm"
        rmse_f, rmse_ir = np.sqrt(np.mean(e_f ** 2)), np.sqrt(np.mean(e_ir ** 2))
        assert rmse_f <= rmse_ir, f"node {node}: fused RMSE {rmse_f:.2f} > IR {rmse_ir:.2f} mm"
