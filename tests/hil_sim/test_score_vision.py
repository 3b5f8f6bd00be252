"""`wheelsink score`'s vision keys on a constructed run: the 50 Hz sample-and-hold series (`vision`, the series the
issue compares fused and IR with), the frames' own instants (`vision_at_frames`) and the fused estimate at those
same instants (`fused_at_vision_frames`)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from hil_sim.tools.score_vision import fill_vision

STEP_US = 20_000


def _write(run: Path, n_steps: int = 400) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n_steps) * STEP_US
    z = 20.0 + 0.5 * t / 1e6  # true sinkage grows 0.5 mm/s
    with open(run / "truth.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["node_id", "mcu_time_us", "sinkage_mm", "section"])
        for ti, zi in zip(t, z, strict=True):
            w.writerow([1, int(ti), f"{zi:.6f}", "a" if ti < 4e6 else "b"])
    (run / "messages.jsonl").write_text("".join(json.dumps({"msg": "STATE", "node": 1, "mcu_time_us": int(ti)}) + "\n"
                                                for ti in t))
    # vision every 10th step (5 Hz), reading 1 mm deep; one frame without a measurement
    vis = [{"node": 1, "capture_time_us": int(t[k]), "sinkage_mm": float(z[k]) + 1.0} for k in range(0, n_steps, 10)]
    vis[30] = {"node": 1, "capture_time_us": vis[30]["capture_time_us"], "sinkage_mm": None, "reason": "occluded"}
    (run / "vision.jsonl").write_text("".join(json.dumps(v) + "\n" for v in vis))
    return t, z


def test_vision_is_scored_as_a_50hz_series_and_at_its_frames_beside_fused(tmp_path: Path) -> None:
    t, z = _write(tmp_path)
    fused = [{"msg": "FUSED", "node": 1, "mcu_time_us": int(ti), "sinkage_mm": float(zi) - 0.5}
             for ti, zi in zip(t, z, strict=True)]  # the fused estimate 0.5 mm shallow
    result = {"sinkage_rmse_mm": {}, "sinkage_bias_mm": {},
              "sections": [{"name": n, "sinkage_rmse_mm": {}, "sinkage_bias_mm": {}} for n in ("a", "b")]}
    msgs = [json.loads(x) for x in (tmp_path / "messages.jsonl").read_text().splitlines()]
    fill_vision(result, tmp_path, 0, msgs, fused)

    # independent expectation: after the 2 s convergence, the held value is the newest measured frame's (truth at
    # its capture + 1 mm); the true sinkage has grown by 0.5 mm/s since
    keep = t >= 2e6
    caps = np.arange(0, len(t), 10) * STEP_US
    caps = caps[caps != 30 * 10 * STEP_US]
    held_cap = caps[np.searchsorted(caps, t[keep], side="right") - 1]
    e_held = 1.0 - 0.5 * (t[keep] - held_cap) / 1e6
    assert result["sinkage_rmse_mm"]["vision"] == pytest.approx(np.sqrt(np.mean(e_held ** 2)), abs=1e-5)
    assert result["sinkage_bias_mm"]["vision"] == pytest.approx(np.mean(e_held), abs=1e-5)
    assert result["sinkage_rmse_mm"]["vision_at_frames"] == pytest.approx(1.0, abs=1e-5)
    assert result["sinkage_rmse_mm"]["fused_at_vision_frames"] == pytest.approx(0.5, abs=1e-5)
    assert result["sinkage_bias_mm"]["fused_at_vision_frames"] == pytest.approx(-0.5, abs=1e-5)
    assert result["vision_frames_compared"] == int(np.sum(caps >= 2e6))
    b = result["sections"][1]
    in_b = t[keep] >= 4e6
    assert b["sinkage_rmse_mm"]["vision"] == pytest.approx(np.sqrt(np.mean(e_held[in_b] ** 2)), abs=1e-5)
    assert b["sinkage_rmse_mm"]["vision_at_frames"] == pytest.approx(1.0, abs=1e-5)
    assert result["vision"]["no_measurement"] == {"occluded": 1}
    assert result["vision"]["per_node"]["1"]["rmse_50hz_mm"] == pytest.approx(result["sinkage_rmse_mm"]["vision"])


def test_without_fused_records_the_like_for_like_keys_are_null(tmp_path: Path) -> None:
    _write(tmp_path)
    result = {"sinkage_rmse_mm": {}, "sinkage_bias_mm": {}, "sections": []}
    fill_vision(result, tmp_path, 0, [json.loads(x) for x in (tmp_path / "messages.jsonl").read_text().splitlines()])
    assert result["sinkage_rmse_mm"]["vision"] is not None
    assert result["sinkage_rmse_mm"]["fused_at_vision_frames"] is None and result["vision_frames_compared"] == 0
