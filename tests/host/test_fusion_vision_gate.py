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
from protocol.generated.messages import Fault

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
    from tests.conftest import run_scenario_text

    tmp = tmp_path_factory.mktemp("gate")
    run_scenario_text(tmp, STEP, 14.0, SimOptions(seed=5), mcap=False)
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


@pytest.fixture(scope="module")
def foldback_run(tmp_path_factory) -> tuple[list[dict], dict[int, dict]]:
    """flat-dense-ssc3 with the IR's target at 20 mm for 1 s from 6 s: on the GP2Y0A41's fold-back branch, read as
    a farther target, inside the range: the MCU does not flag it."""
    from hil_sim.faults import parse_fault_arg
    from hil_sim.runner import SimOptions
    from hil_sim.tools.run import run_scenario
    from tests.conftest import POSIX_FW, require_file

    require_file(POSIX_FW, "run `make posix`")
    out = tmp_path_factory.mktemp("fold") / "run"
    run_scenario("flat-dense-ssc3", out, 12.0, SimOptions(seed=3, mcus=1, timed_faults=(
        parse_fault_arg("ir_out_of_range@6+1:distance_mm=20"),)), mcap=False)
    msgs = [json.loads(x) for x in (out / "messages.jsonl").read_text().splitlines() if x]
    with open(out / "truth.csv") as f:
        truth = {int(r["mcu_time_us"]): r for r in csv.DictReader(f) if int(r["node_id"]) == 1}
    return [m for m in msgs if m.get("msg") in ("STATE", "STANCE_EVENT")], truth


def test_an_unflagged_ir_foldback_is_gated_while_vision_confirms_the_prior(foldback_run):
    msgs, truth = foldback_run
    fault = [m for m in msgs if m["msg"] == "STATE" and 6.05e6 <= m["mcu_time_us"] < 6.95e6]
    ir_err = [m["ir_sinkage_mm"] - float(truth[m["mcu_time_us"]]["sinkage_mm"]) for m in fault]
    assert not any(m["fault_flags"] & Fault.IR_BELOW_RANGE for m in fault)  # unflagged ...
    assert min(ir_err) > 5 and float(np.median(ir_err)) > 20  # ... and 10-30 mm off
    vision = _vision(truth)
    steps, _, filters = replay(msgs, vision)
    st = filters[1].stats()
    err = {s["mcu_time_us"]: s["sinkage_mm"] - float(truth[s["mcu_time_us"]]["sinkage_mm"]) for s in steps}
    window = [e for t, e in err.items() if 6e6 <= t < 8e6]
    assert st["ir_rejected"]["innovation"] >= 40 and st["ir_gate_jumps"] == 0
    assert float(np.sqrt(np.mean(np.square(window)))) < 3.5 and max(map(abs, window)) < 12.0  # (the ramps in and out)
    in_fault = {m["mcu_time_us"] for m in fault}
    assert np.mean([s["ir_reject"] == "innovation" for s in steps if s["mcu_time_us"] in in_fault]) > 0.8
    open_steps = replay(msgs, vision, noise=FusionNoise(vision_gate_p=1e-300, ir_gate_p=1e-300))[0]
    open_window = [s["sinkage_mm"] - float(truth[s["mcu_time_us"]]["sinkage_mm"]) for s in open_steps
                   if 6e6 <= s["mcu_time_us"] < 8e6]
    assert float(np.sqrt(np.mean(np.square(open_window)))) > 10.0  # without the gates: the fold-back taken whole


def test_without_a_camera_an_ir_run_is_taken_after_ir_gate_run_frames(foldback_run):
    """Nothing confirms the prior: after `ir_gate_run` frames (0.5 s) the IR is followed, counted as a jump."""
    msgs, truth = foldback_run
    steps, _, filters = replay(msgs)
    st = filters[1].stats()
    assert st["ir_gate_jumps"] >= 1
    gated = [s for s in steps if s["ir_reject"] == "innovation" and s["mcu_time_us"] >= 6e6]
    k = FusionNoise().ir_gate_run
    assert k - 1 <= len(gated) <= 3 * k  # the first run held, the jump taken (and the return)
    first = min(s["mcu_time_us"] for s in gated)
    held = [s["sinkage_mm"] - float(truth[s["mcu_time_us"]]["sinkage_mm"]) for s in steps
            if first <= s["mcu_time_us"] < first + (k - 1) * 20_000]
    assert max(map(abs, held)) < 3.0
