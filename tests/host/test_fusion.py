"""Sinkage fusion (host/fusion) against the simulator's truth and against constructed cases.

The simulator runs the real firmware; vision results are made from the truth with [WL] Table 3's
noise (1.6 mm) at 5 Hz and reach the filter 0.3 s after their capture, as a camera pipeline's would.
"""

from __future__ import annotations

import copy
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from host.fusion.filter import VISION_STALE_S, SinkageFusion
from host.fusion.geometry import IrGeometry, slope_error_mm
from host.fusion.noise import FusionNoise
from host.fusion.replay import replay

UPHILL = """
name = "fusion-uphill"
duration_s = 16
[rover]
mcus = 1
[[section]]
name = "approach"
length_m = 0.4
soil = "SSC-3"
[[section]]
name = "uphill"
length_m = 1.4
soil = "SSC-3"
slope_deg = 7
"""
FLAT = """
name = "fusion-flat"
duration_s = 12
[rover]
mcus = 1
[[section]]
name = "flat"
length_m = 2.0
soil = "SSC-3"
"""


def _run(tmp: Path, text: str, duration: float, faults: tuple[str, ...] = ()) -> Path:
    from hil_sim.faults import parse_fault_arg
    from hil_sim.runner import SimOptions
    from hil_sim.tools.run import run_scenario

    scen = tmp / "scenario.toml"
    scen.write_text(text)
    out = tmp / "run"
    run_scenario(str(scen), out, duration, SimOptions(timed_faults=tuple(parse_fault_arg(f) for f in faults)))
    return out


def _load(run: Path) -> tuple[list[dict], dict[int, dict], list[dict]]:
    msgs = [json.loads(line) for line in (run / "messages.jsonl").read_text().splitlines() if line]
    with open(run / "truth.csv") as f:
        truth = {int(r["mcu_time_us"]): r for r in csv.DictReader(f) if int(r["node_id"]) == 1}
    with open(run / "truth_midstance.csv") as f:
        mid = [r for r in csv.DictReader(f) if int(r["node_id"]) == 1]
    return msgs, truth, mid


def _vision(truth: dict[int, dict], seed: int = 1, until_us: float = math.inf) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for t, r in sorted(truth.items()):
        if int(r["step"]) % 10 == 0 and t <= until_us:
            out.append({"node": 1, "capture_time_us": t, "sinkage_mm": float(r["sinkage_mm"]) + rng.normal(0, 1.6),
                        "quality": 1.0})
    return out


def _errors(msgs, truth, steps, vision, section: str | None = None, t_min_us: float = 2e6):
    fused = {s["mcu_time_us"]: s for s in steps}
    vt = np.array([v["capture_time_us"] for v in vision])
    vz = np.array([v["sinkage_mm"] for v in vision])
    e_ir, e_f, e_v = [], [], []
    for m in msgs:
        if m.get("msg") != "STATE" or m["mcu_time_us"] < t_min_us:
            continue
        r = truth[m["mcu_time_us"]]
        if section and r["section"] != section:
            continue
        z = float(r["sinkage_mm"])
        e_ir.append(m["ir_sinkage_mm"] - z)
        e_f.append(fused[m["mcu_time_us"]]["sinkage_mm"] - z)
        j = np.searchsorted(vt, m["mcu_time_us"], side="right") - 1
        e_v.append(vz[j] - z if j >= 0 else np.nan)
    return np.array(e_ir), np.array(e_f), np.array(e_v)


def _rms(e: np.ndarray) -> float:
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e ** 2)))


@pytest.fixture(scope="module")
def uphill_run(tmp_path_factory, request) -> Path:
    from tests.conftest import POSIX_FW, require_file

    require_file(POSIX_FW, "run `make posix`")
    return _run(tmp_path_factory.mktemp("uphill"), UPHILL, 16.0)


def test_eq4_slope_error_matches_the_simulators_ray_cast(uphill_run):
    msgs, truth, _ = _load(uphill_run)
    geo = IrGeometry()
    raw, corrected = [], []
    for m in msgs:
        if m.get("msg") != "STATE" or m["fault_flags"]:
            continue
        r = truth[m["mcu_time_us"]]
        if r["section"] != "uphill" or float(r["terrain_pitch_rad"]) < math.radians(6.9):
            continue
        e = m["ir_sinkage_mm"] - float(r["sinkage_mm"])
        c = slope_error_mm(geo, m["theta_w_rad"], m["roll_rad"], m["pitch_rad"], m["ir_distance_mm"],
                           float(r["terrain_pitch_rad"]), float(r["terrain_roll_rad"]))
        raw.append(e)
        corrected.append(e - c)
    raw_rms, cor_rms = _rms(np.array(raw)), _rms(np.array(corrected))
    assert raw_rms > 5.0  # the slope-induced error is there (~7 mm rms at 7 deg)
    assert cor_rms < raw_rms / 3, (raw_rms, cor_rms)


def test_fusion_beats_both_sources_on_a_slope(uphill_run):
    msgs, truth, mid = _load(uphill_run)
    vision = _vision(truth)
    steps, cycles, filters = replay(msgs, vision, delay_s=0.3)
    e_ir, e_f, e_v = _errors(msgs, truth, steps, vision, "uphill")
    better = min(_rms(e_ir), _rms(e_v))
    assert _rms(e_f) <= 0.7 * better, (_rms(e_f), _rms(e_ir), _rms(e_v))
    st = filters[1].stats()
    assert st["vision_applied"] >= len(vision) - 2 and st["vision_too_old"] == 0  # the last arrive after the run
    # the slope state converges towards the true 7 deg once on the slope
    late = [s["terrain_pitch_deg"] for s in steps if truth[s["mcu_time_us"]]["section"] == "uphill"][-100:]
    assert abs(np.mean(late) - 7.0) < 2.0, np.mean(late)
    # per stance cycle: the fused midstance beats the MCU's IR midstance
    tm = np.array([int(r["mcu_time_us"]) for r in mid])
    zm = np.array([float(r["sinkage_mm"]) for r in mid])
    ef, ei = [], []
    for c in cycles:
        j = int(np.argmin(abs(tm - c["midstance_time_us"])))
        assert abs(tm[j] - c["midstance_time_us"]) < 20_000
        assert c["sinkage_var_mm2"] > 0
        ef.append(c["sinkage_mm"] - zm[j])
        ei.append(c["ir_midstance_mm"] - zm[j])
    assert len(cycles) >= 5
    assert _rms(np.array(ef)) < _rms(np.array(ei))


def test_late_vision_gives_the_same_estimate_as_vision_on_time(uphill_run):
    msgs, truth, _ = _load(uphill_run)
    vision = _vision(truth)
    on_time = replay(msgs, vision, delay_s=0.0)[2][1]
    late = replay(msgs, vision, delay_s=0.45)[2][1]
    # every vision frame captured up to 0.5 s before the end has arrived in both: same history after that
    t_cmp = late.history[-1].t_us - 500_000
    a = next(nd for nd in late.history if nd.t_us >= t_cmp)
    b = next(nd for nd in on_time.history if nd.t_us >= t_cmp)
    assert a.t_us == b.t_us and a.vision == b.vision
    np.testing.assert_allclose(a.x, b.x, atol=1e-7)
    np.testing.assert_allclose(a.P, b.P, atol=1e-9)
    # a history held at 3 s: results 5 s late are beyond it, counted, not applied
    too_late = replay(msgs, vision, delay_s=5.0, max_history_s=3.0)[2][1]
    assert too_late.stats()["vision_applied"] == 0 and too_late.stats()["vision_too_old"] > 0
    # sized from the observed latency (the default): the first are dropped, then the history covers them
    sized = replay(msgs, vision, delay_s=5.0)[2][1].stats()
    assert 0 < sized["vision_too_old"] < sized["vision_applied"]


def test_vision_that_stops_leaves_the_filter_coasting_and_saying_so(uphill_run):
    msgs, truth, _ = _load(uphill_run)
    stop_us = 8e6
    steps = replay(msgs, _vision(truth, until_us=stop_us), delay_s=0.3)[0]
    before = [s for s in steps if 4e6 < s["mcu_time_us"] <= stop_us + 0.3e6]
    after = [s for s in steps if s["mcu_time_us"] > stop_us + VISION_STALE_S * 1e6 + 0.05e6]
    assert not any(s["vision_stale"] for s in before)
    assert all(s["vision_stale"] for s in after)
    var_before = np.mean([s["sinkage_var_mm2"] for s in before])
    var_after = [s["sinkage_var_mm2"] for s in after]
    assert var_after[-1] > 2 * var_before
    assert var_after[-1] > var_after[0]  # still growing while coasting (the IR bias is unobserved)


def test_unusable_ir_gets_no_weight():
    f = SinkageFusion(1)
    base = {"msg": "STATE", "roll_rad": 0.0, "pitch_rad": 0.0, "theta_w_rad": 0.0, "ir_distance_mm": 90.0,
            "fault_flags": 0, "phase": 4}
    rng = np.random.default_rng(0)
    for k in range(100):
        rec = dict(base, step=k, mcu_time_us=k * 20_000, ir_adc=1500 + int(rng.integers(-20, 20)),
                   ir_sinkage_mm=30.0 + rng.normal(0, 1))
        f.on_state(rec)
    x_before = f.kf.x[0]
    # the MCU flags below range (fold-back): a wild value that must not move the estimate
    out = f.on_state(dict(base, step=100, mcu_time_us=100 * 20_000, ir_adc=3000, ir_sinkage_mm=80.0, fault_flags=1))
    assert not out.ir_used and out.ir_reject == "below_range"
    assert abs(f.kf.x[0] - x_before) < 0.5
    # stuck: the same ADC count frame after frame; all of the run is rejected, its first frames too
    outs = [f.on_state(dict(base, step=101 + k, mcu_time_us=(101 + k) * 20_000, ir_adc=2222, ir_sinkage_mm=45.0))
            for k in range(20)]
    # (a 15 mm jump in single-leg stance: the innovation gate holds the first ones before the run is long enough)
    assert [o.ir_reject for o in outs[:3]] == ["innovation"] * 3
    assert all(o.ir_reject == "stuck" for o in outs[3:])
    assert abs(outs[-1].sinkage_mm - 30.0) < 1.5, outs[-1].sinkage_mm  # the earlier stuck frames were retracted
    assert f.stats()["ir_rejected"]["stuck"] == 20  # all of the run, the 3 retracted frames included
    nan = f.on_state(dict(base, step=200, mcu_time_us=200 * 20_000, ir_adc=1, ir_sinkage_mm=float("nan")))
    assert nan.ir_reject == "not_finite"


def test_reset_mid_cycle_and_faults_on_the_real_firmware(tmp_path, posix_fw):
    run = _run(tmp_path, FLAT, 12.0, faults=("reset@5.1", "ir_stuck@8+1:adc=2000"))
    msgs, truth, _ = _load(run)
    states = [m for m in msgs if m.get("msg") == "STATE"]
    assert any(b["step"] < a["step"] for a, b in zip(states, states[1:], strict=False)), "no reset seen"
    steps, cycles, filters = replay(msgs, _vision(truth), delay_s=0.3)
    st = filters[1].stats()
    assert st["discontinuities"] >= 1
    assert st["ir_rejected"].get("stuck", 0) >= 40  # 1 s at 50 Hz, the first frames retracted too
    # the MCU's own clock restarted at the reset: truth rows are keyed by the MCU time, so score per segment
    errs = []
    for s in steps:
        r = truth.get(s["mcu_time_us"])
        if r is not None and float(r["t_s"]) > 2.0:
            errs.append(s["sinkage_mm"] - float(r["sinkage_mm"]))
    assert _rms(np.array(errs)) < 1.5
    assert cycles and all(c["sinkage_var_mm2"] > 0 for c in cycles)


def test_noise_parameters_are_validated():
    with pytest.raises(ValueError, match="ir_sd_mm"):
        FusionNoise(ir_sd_mm=0.0)
    with pytest.raises(ValueError, match="vision_sd_mm"):
        FusionNoise(vision_sd_mm=float("nan"))
    f = SinkageFusion(1)
    assert f.on_vision({"node": 1, "capture_time_us": 0, "sinkage_mm": None}) == "no sinkage"
    assert f.on_vision({"node": 1, "capture_time_us": 0, "sinkage_mm": 3.0, "quality": 0.1}).startswith("quality")
    assert copy.deepcopy(f.stats())["vision_rejected"] == 2


def test_vision_that_stops_on_the_pty_path(tmp_path, posix_fw):
    """The daemon's estimation stage on the simulator's pty: vision results (truth + noise, 0.3 s late, from the
    simulation thread like a camera stage's) stop at 5 s; the fused output says so and its variance grows."""
    from hil_sim.tools.run import run_scenario

    scen = tmp_path / "s.toml"
    scen.write_text(FLAT)
    rng = np.random.default_rng(7)
    queue: list[tuple[int, dict]] = []

    def ready(daemon, sim) -> None:
        def on_step(step: int, truths: dict) -> None:
            tr = truths.get(1)
            if tr is not None and step % 10 == 0 and tr.t_s < 5.0:
                queue.append((step + 15, {"node": 1, "capture_us": int(round(tr.t_s * 1e6)),
                                          "sinkage_mm": tr.sinkage_mm + rng.normal(0, 1.6), "quality": 0.9}))
            while queue and queue[0][0] <= step:
                daemon.estimation.on_vision(queue.pop(0)[1])

        sim.step_listeners.append(on_step)

    out = tmp_path / "run"
    run_scenario(str(scen), out, 10.0, on_daemon_ready=ready, mcap=False)
    fused = [json.loads(x) for x in (out / "estimates.jsonl").read_text().splitlines() if '"FUSED"' in x]
    before = [f for f in fused if 2e6 < f["mcu_time_us"] < 5e6]
    after = [f for f in fused if f["mcu_time_us"] > 6.5e6]
    assert before and not any(f["vision_stale"] for f in before)
    assert after and all(f["vision_stale"] for f in after)
    assert after[-1]["sinkage_var_mm2"] > 2 * np.mean([f["sinkage_var_mm2"] for f in before])
    stats = json.loads((out / "daemon_stats.json").read_text())["estimation"]["fusion"]
    (st,) = stats.values()
    assert st["vision_applied"] >= 20 and st["stale_episodes"] == 1
