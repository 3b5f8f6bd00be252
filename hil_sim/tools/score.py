"""`wheelsink score DIR`: metrics of a run against the simulator's ground truth, as one JSON object.

Keys and units are the project's result keys (README: `wheelsink score`); they stay fixed. A metric whose source did
not run (or produced no finite value) is null, never a made-up number.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np

from hil_sim.tools.score_estimation import fill_estimation
from hil_sim.tools.score_vision import fill_vision
from host.cli import Command
from host.timebase import mcu_time_diff_us
from protocol.codec import LOSS_CAUSES

CONVERGENCE_S = 2.0  # attitude and sinkage errors are scored after the filters have converged
MIDSTANCE_MATCH_S = 0.5  # a detected midstance within this of a true one is that cycle


class ScoreError(ValueError):
    pass


def _read_jsonl(path: Path) -> list[dict]:
    out = []
    if not path.exists():
        return out
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a torn last line after a crash costs that line only
    return out


def _rmse(err: np.ndarray) -> float | None:
    err = err[np.isfinite(err)]
    return None if err.size == 0 else float(np.sqrt(np.mean(err**2)))


def _bias(err: np.ndarray) -> float | None:
    err = err[np.isfinite(err)]
    return None if err.size == 0 else float(np.mean(err))


def _col(records: list[dict], key: str) -> np.ndarray:
    return np.array([np.nan if r.get(key) is None else float(r[key]) for r in records], dtype=float)


def score(run_dir: Path) -> dict:
    run_dir = Path(run_dir)
    summary_p, stats_p = run_dir / "sim_summary.json", run_dir / "daemon_stats.json"
    if not summary_p.exists() and not stats_p.exists():
        raise ScoreError(f"{run_dir}: no sim_summary.json or daemon_stats.json (is this a run directory?)")
    summary = json.loads(summary_p.read_text()) if summary_p.exists() else {}
    stats = json.loads(stats_p.read_text()) if stats_p.exists() else {}
    wheels = stats.get("wheels", {})
    messages = _read_jsonl(run_dir / "messages.jsonl")

    lost = dict.fromkeys(LOSS_CAUSES, 0)
    decoded = 0
    for w in wheels.values():
        decoded += w["decoder"]["decoded"]
        for k, v in w["decoder"]["lost_by_cause"].items():
            lost[k] = lost.get(k, 0) + v
    nodes = summary.get("nodes") or {}
    expected = sum(n["frames_sent"] for n in nodes.values()) if nodes else None
    via_can = bool(wheels) and all(name.startswith("can") for name in wheels)
    if via_can and summary.get("can"):
        expected = summary["can"]["messages_sent"]  # the daemon read the CAN bus, not the serial ports
    damaged = sum(n["frames_damaged_total"] for n in nodes.values()) if nodes else None
    n_nodes = max(1, len(nodes))
    frames = {
        "expected": expected,
        "decoded": decoded if wheels else None,
        "decoded_ratio": (decoded / expected) if wheels and expected else None,
        "lost_by_cause": lost if wheels else None,
        "lost_total": sum(lost.values()) if wheels else None,
        "damaged_by_simulator": damaged,
        "link": "can" if via_can else "serial",
        "state_expected": None if summary.get("expected_state_frames") is None
        else summary["expected_state_frames"] * (n_nodes if nodes else 1),
        "state_decoded": sum(1 for m in messages if m.get("msg") == "STATE"),
    }
    # Every frame the MCUs sent is either decoded or counted lost under some cause (null: not known).
    lost_total = frames["lost_total"]
    frames["accounted"] = None if expected is None or lost_total is None else decoded + lost_total == expected
    frames["unaccounted"] = None if frames["accounted"] is None else expected - decoded - lost_total

    result: dict = {
        "run": {"dir": str(run_dir), "scenario": summary.get("scenario"), "seed": summary.get("seed"),
                "duration_s": summary.get("duration_s"), "nodes": sorted(int(k) for k in nodes) or None},
        "frames": frames,
        "attitude_rmse_deg": {"roll": None, "pitch": None},
        "sinkage_rmse_mm": {"ir": None, "vision": None, "fused": None},
        "sinkage_bias_mm": {"ir": None, "vision": None, "fused": None},
        "midstance": {"cycles_true": None, "cycles_detected": None,
                      "rmse_mm": {"ir": None, "vision": None, "fused": None}},
        "sections": [],
        "traffic": {"eta_rmse": None, "class_accuracy": None},
        "latency_ms": {"p50": None, "p99": None},
        "camera": None,
        "stance": {"phase_accuracy": None, "leg_index_accuracy": None},
    }
    cam_p = run_dir / "camera_summary.json"
    if cam_p.exists():
        cam = json.loads(cam_p.read_text())["camera"]
        received = sum(c["frames"] for c in stats.get("cameras", {}).values()) if stats else None
        result["camera"] = {"spec": cam.get("spec"), "frames_taken": cam["frames_taken"],
                            "frames_dropped": cam["frames_dropped"], "frames_received": received,
                            "frames_with_truth": sum(1 for f in camera_frames_with_truth(run_dir)
                                                     if f.get("truth_sinkage_mm") is not None)}

    truth_p = run_dir / "truth.csv"
    states = [m for m in messages if m.get("msg") == "STATE"]
    if truth_p.exists() and states:
        with open(truth_p) as f:
            # (node id, MCU time) -> truth row
            truth = {(int(r["node_id"]), int(r["mcu_time_us"])): r for r in csv.DictReader(f)}
        t0 = min(t for _, t in truth) if truth else 0
        pairs = []
        for s in states:
            key = (s.get("node") or 1, s["mcu_time_us"])
            if key in truth and (s["mcu_time_us"] - t0) / 1e6 >= CONVERGENCE_S:
                pairs.append((s, truth[key]))
        if pairs and "phase" in pairs[0][1]:
            # Stance phase and stance leg per step, vs truth (they differ only near the transitions).
            result["stance"] = {
                "phase_accuracy": sum(int(t["phase"]) == e["phase"] for e, t in pairs) / len(pairs),
                "leg_index_accuracy": sum(int(t["leg_index"]) == e["leg_index"] for e, t in pairs) / len(pairs),
            }
        if pairs:
            att, sink_rmse, sink_bias = _errors(pairs)
            result["attitude_rmse_deg"] = att
            result["sinkage_rmse_mm"]["ir"], result["sinkage_bias_mm"]["ir"] = sink_rmse, sink_bias
        for sec in summary.get("sections") or []:
            sp = [p for p in pairs if p[1].get("section") == sec["name"]]
            entry = {"name": sec["name"], "soil": sec.get("soil"), "preparation": sec.get("preparation"),
                     "slope_deg": sec.get("slope_deg"), "cross_slope_deg": sec.get("cross_slope_deg"),
                     "slip": sec.get("slip"), "samples": len(sp),
                     "sinkage_rmse_mm": {"ir": None, "vision": None, "fused": None},
                     "sinkage_bias_mm": {"ir": None, "vision": None, "fused": None},
                     "attitude_rmse_deg": {"roll": None, "pitch": None}}
            if sp:
                att, r, b = _errors(sp)
                entry["attitude_rmse_deg"] = att
                entry["sinkage_rmse_mm"]["ir"], entry["sinkage_bias_mm"]["ir"] = r, b
            result["sections"].append(entry)

    mid_p = run_dir / "truth_midstance.csv"
    if mid_p.exists():
        result["midstance"].update(_score_midstance(mid_p, messages, summary, bool(wheels)))
    estimates = _read_jsonl(run_dir / "estimates.jsonl")
    fill_estimation(result, run_dir, estimates, messages)
    fill_vision(result, run_dir, int(summary.get("mcu_clock_start_us") or 0), messages, estimates)
    return result


def camera_frames_with_truth(run_dir: Path) -> list[dict]:
    """The daemon's camera log (camera.jsonl) joined with the simulator's camera truth (camera_truth.jsonl)
    by frame index and capture time: each record gains `truth_sinkage_mm` (None without a truth)."""
    run_dir = Path(run_dir)
    truth = {(t.get("index"), round(float(t["capture_time_s"]), 6)): t
             for t in _read_jsonl(run_dir / "camera_truth.jsonl") if t.get("capture_time_s") is not None}
    out = []
    for f in _read_jsonl(run_dir / "camera.jsonl"):
        t = truth.get((f.get("index"), round(float(f.get("capture_time_s", math.nan)), 6)))
        out.append({**f, "truth_sinkage_mm": None if t is None else t.get("sinkage_mm")})
    return out


def _errors(pairs: list[tuple[dict, dict]]) -> tuple[dict, float | None, float | None]:
    """Attitude RMSE (deg) and IR sinkage RMSE / bias (mm) of (STATE record, truth row) pairs."""
    est = [p[0] for p in pairs]
    tru = [p[1] for p in pairs]
    att = {}
    for key in ("roll", "pitch"):
        e = _col(est, f"{key}_rad") - np.array([float(t[f"{key}_rad"]) for t in tru])
        r = _rmse(e)
        att[key] = None if r is None else math.degrees(r)
    e = _col(est, "ir_sinkage_mm") - np.array([float(t["sinkage_mm"]) for t in tru])
    return att, _rmse(e), _bias(e)




def _score_midstance(mid_p: Path, messages: list[dict], summary: dict, daemon_ran: bool) -> dict:
    """Per node: true cycles vs STANCE_EVENTs, then pooled."""
    with open(mid_p) as f:
        rows = list(csv.DictReader(f))
    node_ids = sorted({int(r["node_id"]) for r in rows}) or [1]
    per_node = []
    for node in node_ids:
        true_mid = [(int(r["mcu_time_us"]), float(r["sinkage_mm"])) for r in rows if int(r["node_id"]) == node]
        events = [m for m in messages if m.get("msg") == "STANCE_EVENT" and (m.get("node") or 1) == node]
        per_node.append(_score_node_midstance(true_mid, events, summary, daemon_ran))
    out: dict = {"cycles_true": sum(p["cycles_true"] for p in per_node)}
    if not daemon_ran:
        return out
    for k in ("cycles_detected", "cycles_matched", "cycles_missed", "events_spurious"):
        out[k] = sum(p[k] for p in per_node)
    errs = np.concatenate([p["_errs"] for p in per_node]) if per_node else np.array([])
    dts = np.concatenate([p["_dt_ms"] for p in per_node]) if per_node else np.array([])
    out["time_rmse_ms"] = _rmse(dts) if dts.size else None
    out["rmse_mm"] = {"ir": _rmse(errs) if errs.size else None, "vision": None, "fused": None}
    out["bias_mm"] = {"ir": _bias(errs) if errs.size else None, "vision": None, "fused": None}
    return out


def _score_node_midstance(true_mid: list[tuple[int, float]], events: list[dict], summary: dict,
                          daemon_ran: bool) -> dict:
    start_us = summary.get("mcu_clock_start_us", 0)
    end_us = start_us + int(summary.get("duration_s", 0) * 1e6)
    if len(true_mid) >= 2:
        period_us = float(np.median(np.diff([t for t, _ in true_mid])))
    else:
        period_us = 0.0
    # A cycle's event is sent when its single-leg stance ends, about half a period after midstance:
    # cycles whose stance had not ended when the run stopped could not have been reported yet.
    scorable = [tm for tm in true_mid if tm[0] + 0.5 * period_us <= end_us]
    out: dict = {"cycles_true": len(scorable)}
    if not daemon_ran:
        return out
    matched: dict[int, dict] = {}
    spurious = 0
    for ev in events:
        t_ev = ev.get("midstance_time_us")
        if t_ev is None or not scorable:
            spurious += 1
            continue
        i = min(range(len(scorable)), key=lambda k: abs(mcu_time_diff_us(t_ev, scorable[k][0])))
        if abs(mcu_time_diff_us(t_ev, scorable[i][0])) > MIDSTANCE_MATCH_S * 1e6 or i in matched:
            spurious += 1  # no true cycle near it, or a second event for the same cycle
            continue
        matched[i] = ev
    errs, dt_ms = [], []
    for i, ev in matched.items():
        v = ev.get("midstance_sinkage_mm")
        errs.append(np.nan if v is None else v - scorable[i][1])
        dt_ms.append(mcu_time_diff_us(ev["midstance_time_us"], scorable[i][0]) / 1000.0)
    out.update({
        "cycles_detected": len(events),
        "cycles_matched": len(matched),
        "cycles_missed": len(scorable) - len(matched),
        "events_spurious": spurious,
        "_errs": np.array(errs, dtype=float),
        "_dt_ms": np.array(dt_ms, dtype=float),
    })
    return out


def main_score(run_dir: str) -> int:
    try:
        print(json.dumps(score(Path(run_dir)), indent=2))
    except ScoreError as e:
        print(f"wheelsink score: {e}")
        return 2
    return 0


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir")


COMMAND = Command("score", "metrics of a run directory vs its ground truth, as JSON", _add_arguments,
                  lambda args: main_score(args.dir))
