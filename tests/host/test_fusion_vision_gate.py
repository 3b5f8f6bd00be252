"""The vision innovation gate (host/fusion/filter.py, `_gate_vision`; host/fusion/README.md "Vision innovation gate").

One simulated run on the real firmware: firm ground, then loose SSC-3 (the sinkage steps from a few mm to ~45 mm
within a cycle). Vision is made from the truth with [WL] Table 3's noise at 5 Hz and replayed 0.3 s late, as the
bench does. Expectations are the simulator's truth and the same replay without the injected fault.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from host.fusion.noise import FusionNoise
from host.fusion.replay import replay

STEP = """
name = "gate-step"
duration_s = 14
[rover]
mcus = 1
[[section]]
name = "firm"
length_m = 0.6
soil = "firm"
[[section]]
name = "loose"
length_m = 1.2
soil = "SSC-3"
preparation = "loose"
"""
NO_GATE = FusionNoise(vision_gate_p=1e-300)  # bound 1370: nothing a sinkage camera returns is beyond it


@pytest.fixture(scope="module")
def step_run(tmp_path_factory) -> tuple[list[dict], dict[int, dict]]:
    from hil_sim.runner import SimOptions
    from hil_sim.tools.run import run_scenario
    from tests.conftest import POSIX_FW, require_file

    require_file(POSIX_FW, "run `make posix`")
    tmp = tmp_path_factory.mktemp("gate")
    (tmp / "s.toml").write_text(STEP)
    run_scenario(str(tmp / "s.toml"), tmp / "run", 14.0, SimOptions(seed=5), mcap=False)
    msgs = [json.loads(x) for x in (tmp / "run" / "messages.jsonl").read_text().splitlines() if x]
    with open(tmp / "run" / "truth.csv") as f:
        truth = {int(r["mcu_time_us"]): r for r in csv.DictReader(f) if int(r["node_id"]) == 1}
    return [m for m in msgs if m.get("msg") in ("STATE", "STANCE_EVENT")], truth


def _vision(truth: dict[int, dict], seed: int = 2) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [{"node": 1, "capture_us": t, "sinkage_mm": float(r["sinkage_mm"]) + rng.normal(0, 1.6), "quality": 1.0}
            for t, r in sorted(truth.items()) if int(r["step"]) % 10 == 0]


def _fused(msgs, vision, noise=None) -> tuple[dict[int, float], dict]:
    steps, _, filters = replay(msgs, vision, noise=noise)
    return {s["mcu_time_us"]: s["sinkage_mm"] for s in steps}, filters[1].stats()


def _step_time_us(truth: dict[int, dict]) -> int:
    return min(t for t, r in truth.items() if r["section"] == "loose")


def test_one_confidently_wrong_result_is_gated_and_counted(step_run):
    msgs, truth = step_run
    clean = _vision(truth)
    t_bad = min((v for v in clean if v["capture_us"] >= 10e6), key=lambda v: v["capture_us"])["capture_us"]
    bad = [dict(v, sinkage_mm=v["sinkage_mm"] + 45.0, quality=0.8) if v["capture_us"] == t_bad else v for v in clean]
    ref, ref_st = _fused(msgs, clean)
    got, st = _fused(msgs, bad)
    assert ref_st["vision_rejected_gate"] == 0
    assert st["vision_rejected_gate"] == 1 and st["vision_gate_jumps"] == 0
    assert st["vision_applied"] == ref_st["vision_applied"] - 1
    shift = max(abs(got[t] - ref[t]) for t in ref)
    assert shift < 1.0  # one good result less (loose soil: the IR coasts in DLS), not a 45 mm one more
    without, _ = _fused(msgs, [v for v in clean if v["capture_us"] != t_bad])
    assert max(abs(got[t] - without[t]) for t in ref) < 1e-9  # as if it had never come
    # the FUSED record says so from the result's arrival on
    steps = replay(msgs, bad)[0]
    assert {s["vision_rejected_gate"] for s in steps if s["mcu_time_us"] >= t_bad + 0.3e6} == {1}
    assert all(s["vision_rejected_gate"] == 0 for s in steps if s["mcu_time_us"] < t_bad)
    # control: without the gate the same result drags the estimate (today's filter: 0.58x -> the bench's 0.50x)
    open_, _ = _fused(msgs, bad, NO_GATE)
    assert max(abs(open_[t] - ref[t]) for t in ref) > 10 * shift + 5.0


def test_a_real_soil_step_is_followed_as_without_the_gate(step_run):
    msgs, truth = step_run
    vision = _vision(truth)
    t0 = _step_time_us(truth)
    deep = np.mean([float(r["sinkage_mm"]) for t, r in truth.items() if t > t0 + 3e6])
    shallow = np.mean([float(r["sinkage_mm"]) for t, r in truth.items() if 2e6 < t < t0])
    assert deep - shallow > 25  # the world gives the step the gate must not take for an outlier
    gated, st = _fused(msgs, vision)
    open_, _ = _fused(msgs, vision, NO_GATE)

    def rms(f, lo, hi):
        e = [f[t] - float(truth[t]["sinkage_mm"]) for t in f if lo <= t < hi]
        return float(np.sqrt(np.mean(np.square(e))))

    assert st["vision_rejected_gate"] <= 1
    for lo, hi in ((t0 - 1e6, t0 + 3e6), (t0 + 3e6, math.inf)):
        assert rms(gated, lo, hi) <= rms(open_, lo, hi) + 0.05


def test_a_step_the_ir_does_not_show_is_taken_after_a_run_of_rejections(step_run):
    """Vision 30 mm deeper from T on while the IR is unchanged (say the IR's spot is on a stone): the first results
    are beyond the gate; `vision_gate_run` of them in a row are a jump and vision sets the sinkage from the first."""
    msgs, truth = step_run
    t_jump = 11_000_000
    vision = [dict(v, sinkage_mm=v["sinkage_mm"] + 30.0) if v["capture_us"] >= t_jump else v for v in _vision(truth)]
    fused, st = _fused(msgs, vision)
    k = FusionNoise().vision_gate_run
    assert st["vision_gate_jumps"] == 1 and st["vision_rejected_gate"] == 0
    # real time: the k-th result is captured (k-1)/5 Hz after the jump and arrives 0.3 s later
    settle_us = t_jump + (k - 1) * 200_000 + 300_000 + 200_000
    late = [fused[t] - float(truth[t]["sinkage_mm"]) - 30.0 for t in fused if t >= settle_us]
    assert late and float(np.sqrt(np.mean(np.square(late)))) < 2.5
    # without the run rule the gate would hold the old level for good
    stuck, st_stuck = _fused(msgs, vision, FusionNoise(vision_gate_run=10 ** 6))
    assert st_stuck["vision_rejected_gate"] > 10
    assert float(np.mean([stuck[t] - float(truth[t]["sinkage_mm"]) for t in stuck if t >= settle_us])) < 10.0


def test_the_gate_does_not_lock_vision_out_at_the_start(step_run):
    """The IR off by a table offset (+12 mm, 2.4 σ_b) from the first frame: the wide start prior lets vision in
    and b takes the offset."""
    msgs, truth = step_run
    off = [dict(m, ir_sinkage_mm=m["ir_sinkage_mm"] + 12.0) if m["msg"] == "STATE" and m.get("ir_sinkage_mm")
           is not None else m for m in msgs]
    fused, st = _fused(off, _vision(truth))
    ref, _ = _fused(msgs, _vision(truth))
    assert st["vision_rejected_gate"] == 0 and st["vision_gate_jumps"] == 0
    e = [fused[t] - ref[t] for t in fused if t >= 3e6]
    assert abs(float(np.mean(e))) < 1.0


def test_gate_parameters_are_validated():
    assert 15.1 < FusionNoise().vision_gate_nis < 15.2  # chi-square, 1 dof, tail 1e-4
    for bad in ({"vision_gate_p": 1.0}, {"vision_gate_p": 0.0}, {"vision_gate_run": 1}, {"vision_gate_run": 2.5}):
        with pytest.raises(ValueError, match="vision_gate"):
            FusionNoise(**bad)
