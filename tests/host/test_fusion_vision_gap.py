"""Vision's measurement model (host/fusion/vision_gap.py) and the history sized from the vision latency.

Against the simulator's truth: the real wheel-leg camera renders frames, the host's VBDS measures them, and the
fusion with the gap model (derived on flat-dense-ssc3, README) must beat the same filter treating vision as the
true sinkage, on loose soil it was not derived on.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from host.fusion.filter import HISTORY_MAX_S, HISTORY_S
from host.fusion.replay import replay
from host.fusion.vision_gap import DEFAULT_GAP, VisionGapModel, fit_vision_gap

LOOSE = """
name = "gap-loose"
duration_s = 9
[rover]
mcus = 1
[[section]]
name = "loose"
length_m = 1.5
soil = "SSC-3"
preparation = "loose"
sinkage_cv = 0.05
"""


@pytest.fixture(scope="module")
def loose_camera_run(tmp_path_factory) -> Path:
    from hil_sim.runner import SimOptions
    from tests.conftest import run_scenario_text

    return run_scenario_text(tmp_path_factory.mktemp("gap"), LOOSE, 9.0, SimOptions(seed=7), camera="wheelleg:normal")


def _jsonl(p: Path) -> list[dict]:
    return [json.loads(x) for x in p.read_text().splitlines() if x.strip()]


def _fused_errors(run: Path, **kw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    msgs = [m for m in _jsonl(run / "messages.jsonl") if m.get("msg") in ("STATE", "STANCE_EVENT")]
    vision = [v for v in _jsonl(run / "vision.jsonl") if v.get("node") == 1]
    steps = replay(msgs, vision, delay_s=0.3, **kw)[0]
    with open(run / "truth.csv") as f:
        truth = {int(r["mcu_time_us"]): float(r["sinkage_mm"]) for r in csv.DictReader(f) if int(r["node_id"]) == 1}
    e_f = np.array([s["sinkage_mm"] - truth[s["mcu_time_us"]] for s in steps if s["mcu_time_us"] >= 2e6])
    e_ir = np.array([m["ir_sinkage_mm"] - truth[m["mcu_time_us"]] for m in msgs
                     if m["msg"] == "STATE" and m["mcu_time_us"] >= 2e6])
    e_v = np.array([v["sinkage_mm"] - truth[min(truth, key=lambda t: abs(t - v["capture_time_us"]))]
                    for v in vision if v.get("sinkage_mm") is not None])
    return e_f, e_ir, e_v


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e ** 2)))


def test_gap_model_removes_visions_bias_on_soil_it_was_not_derived_on(loose_camera_run):
    e_f, e_ir, e_v = _fused_errors(loose_camera_run)
    e_plain, _, _ = _fused_errors(loose_camera_run, vision_gap=None)
    assert abs(np.mean(e_v)) > 0.5  # the visible interface is not the true sinkage (else this test shows nothing)
    assert abs(np.mean(e_f)) <= 0.5, np.mean(e_f)
    assert abs(np.mean(e_f)) < abs(np.mean(e_plain))
    assert _rms(e_f) <= 0.7 * min(_rms(e_ir), _rms(e_v)), (_rms(e_f), _rms(e_ir), _rms(e_v))
    assert _rms(e_f) < 0.8 * _rms(e_plain), (_rms(e_f), _rms(e_plain))


def test_derived_gap_explains_the_vision_error_against_truth(loose_camera_run):
    from hil_sim.tools.derive_vision_gap import derive, pairs

    th, z, zv = pairs(loose_camera_run)
    model = derive([loose_camera_run])
    resid = zv - z * np.array([model.gain(t) for t in th])
    assert _rms(resid) < 0.6 * _rms(zv - z)
    # the default (derived on dense soil) explains most of it too, and its gap has the sign of bulge / rut:
    # shallow when the leg leans into the travel, deep when it leans back
    resid_default = zv - z * np.array([DEFAULT_GAP.gain(t) for t in th])
    assert _rms(resid_default) < 0.75 * _rms(zv - z)
    assert DEFAULT_GAP.gain(math.radians(-18)) < 1.0 < DEFAULT_GAP.gain(math.radians(24))


def test_fit_recovers_a_known_gap_and_refuses_bad_input():
    rng = np.random.default_rng(4)
    th = rng.uniform(-0.6, 0.6, 400)
    z = rng.uniform(10, 50, 400)
    true_g = 0.05 * np.sin(2 * th) - 0.02
    zv = z * (1 + true_g) + rng.normal(0, 0.5, 400)
    m = fit_vision_gap(th, z, zv)
    knots = np.array(m.theta_knots_rad)
    inner = np.abs(knots) < 0.55
    np.testing.assert_allclose(np.array(m.rel_gap)[inner], (0.05 * np.sin(2 * knots) - 0.02)[inner], atol=0.01)
    assert 0.35 < m.residual_sd_mm < 0.65
    with pytest.raises(ValueError, match="usable frames"):
        fit_vision_gap(th[:5], z[:5], zv[:5])
    with pytest.raises(ValueError, match="increasing"):
        VisionGapModel((0.1, 0.0), (0.0, 0.0), 1.0)
    assert m.gain(float("nan")) == pytest.approx(1 + np.mean(m.rel_gap))
    assert not m.applies_to(None) and m.applies_to("vbds")


def test_history_grows_with_late_vision_and_stays_bounded(loose_camera_run):
    msgs = [m for m in _jsonl(loose_camera_run / "messages.jsonl") if m.get("msg") in ("STATE", "STANCE_EVENT")]
    vision = [v for v in _jsonl(loose_camera_run / "vision.jsonl") if v.get("node") == 1]
    n = len(vision)
    f = replay(msgs, vision, delay_s=4.0)[2][1]
    st = f.stats()
    # the first late results are dropped (counted), then the history covers the latency and the rest apply
    assert 0 < st["vision_too_old"] < n / 2 and st["vision_applied"] > n / 4
    assert HISTORY_S < st["history_s"] <= HISTORY_MAX_S and st["vision_latency_s"]["max"] >= 3.9
    span = (f.history[-1].t_us - f.history[0].t_us) / 1e6
    assert span <= st["history_s"] + 0.05
    # later than the bound: dropped and counted, the history no longer than the bound
    now = f.history[-1].t_us
    late = {"node": 1, "capture_us": now - int((HISTORY_MAX_S + 2) * 1e6), "sinkage_mm": 40.0, "quality": 1.0,
            "method": "vbds"}
    assert f.on_vision(late) == "older than the history"
    assert f.stats()["vision_too_old"] == st["vision_too_old"] + 1 and f.stats()["history_s"] == HISTORY_MAX_S


def test_replay_delivers_vision_on_its_own_wheels_clock(loose_camera_run):
    """Records are in receipt order: another wheel's telemetry may lead by a second. A result is due when its own
    wheel's telemetry reaches capture + delay, not the other wheel's (that would apply it with no delay at all)."""
    msgs = [m for m in _jsonl(loose_camera_run / "messages.jsonl") if m.get("msg") in ("STATE", "STANCE_EVENT")]
    vision = [v for v in _jsonl(loose_camera_run / "vision.jsonl") if v.get("node") == 1]
    alone = [s for s in replay(msgs, vision, delay_s=0.3)[0] if s["node"] == 1]
    lead = [{**m, "node": 2, "mcu_time_us": m["mcu_time_us"] + 1_000_000} for m in msgs]
    mixed = [m for pair in zip(lead, msgs, strict=True) for m in pair]  # wheel 2's records a second ahead
    both = [s for s in replay(mixed, vision, delay_s=0.3)[0] if s["node"] == 1]
    assert [s["sinkage_mm"] for s in both] == [s["sinkage_mm"] for s in alone]


def test_score_reports_the_live_runs_vision_delivery(loose_camera_run):
    from hil_sim.tools.score import score

    live = score(loose_camera_run)["fusion"]["vision"]["1"]
    n = sum(1 for v in _jsonl(loose_camera_run / "vision.jsonl") if v.get("node") == 1 and v.get("sinkage_mm"))
    assert live["vision_applied"] > 0 and live["vision_too_old"] >= 0
    assert live["vision_applied"] + live["vision_too_old"] <= n
    assert HISTORY_S <= live["history_s"] <= HISTORY_MAX_S and live["vision_latency_s"]["max"] >= 0
