"""hil_sim.tools.camera_frames: a run's camera frames rendered again from its records are the run's frames
(the same truth, and the same vision result when measured again)."""

from __future__ import annotations

import json

from hil_sim.tools.camera_frames import main as camera_frames
from host.cli import main as cli


def test_frames_of_a_run_are_the_runs(tmp_path, posix_fw):
    run = tmp_path / "run"
    assert cli(["run", "--scenario", "flat-loose-ssc3", "--duration", "2", "--out", str(run), "--camera",
                "wheelleg:normal", "--seed", "3", "--no-estimation", "--no-mcap"]) == 0
    out = tmp_path / "frames"
    assert camera_frames([str(run), "--out", str(out), "--at", "0.4", "--at", "1.6", "--debug"]) == 0
    recs = [json.loads(x) for x in (out / "frames.jsonl").read_text().splitlines()]
    assert sorted((r["node"], r["capture_time_s"]) for r in recs) == [(1, 0.4), (1, 1.6), (2, 0.4), (2, 1.6)]
    for r in recs:
        assert (out / r["file"]).exists() and (out / r["file"].replace(".png", "_interface.png")).exists()
        # truth.csv rounds the state (7 decimals for angles, 4 for mm): the same frame to that rounding
        assert abs(r["eq5_sinkage_mm_rerendered"] - r["eq5_sinkage_mm_logged"]) < 1e-3
        run_v, now = r["run_vision"], r["measured_now"]
        assert (run_v["sinkage_mm"] is None) == (now["sinkage_mm"] is None)
        if now["sinkage_mm"] is not None:
            assert abs(run_v["sinkage_mm"] - now["sinkage_mm"]) < 0.05
    assert camera_frames([str(tmp_path / "nothing"), "--out", str(out)]) == 2
