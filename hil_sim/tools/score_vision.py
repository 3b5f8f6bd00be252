"""Score of the daemon's vision stages (vision.jsonl) against the simulator's truth.

Against the true sinkage in truth.csv (node, MCU time), whole run and per section, scored after the first
CONVERGENCE_S as the IR and fused series are:

- `sinkage_rmse_mm.vision` / `sinkage_bias_mm.vision`: the 50 Hz series the issue compares with (every decoded STATE
  frame, the newest measured vision result captured at or before it, held from its capture time — no delivery
  delay, as `make bench`'s vision-only baseline);
- `sinkage_rmse_mm.vision_at_frames` / `sinkage_bias_mm.vision_at_frames`: at the frames' own capture instants only;
- `sinkage_rmse_mm.fused_at_vision_frames` / `sinkage_bias_mm.fused_at_vision_frames`: the fused 50 Hz estimate
  (FUSED records) at those same instants, so like is compared with like;

and `vision`: frames, measured, refusals by reason, and the RMSE against what the image shows (Eq. 5 on the
visible interface rows, `eq5_sinkage_mm` of camera_truth*.jsonl, joined by capture time), per node.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from hil_sim.tools.score_estimation import CONVERGENCE_S


def _read_jsonl(p: Path) -> list[dict]:
    if not p.exists():
        return []
    out = []
    for line in p.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line cut by a crash: the rest is still scored
    return out


def _rmse(e: list[float]) -> float | None:
    a = np.asarray(e, float)
    a = a[np.isfinite(a)]
    return None if a.size == 0 else float(np.sqrt(np.mean(a ** 2)))


def _bias(e: list[float]) -> float | None:
    a = np.asarray(e, float)
    a = a[np.isfinite(a)]
    return None if a.size == 0 else float(np.mean(a))


def fill_vision(result: dict, run_dir: Path, mcu_clock_start_us: int = 0, messages: list[dict] | None = None,
                estimates: list[dict] | None = None) -> None:
    """messages: the records of messages.jsonl (the 50 Hz series' instants); estimates: those of estimates.jsonl."""
    run_dir = Path(run_dir)
    recs = _read_jsonl(run_dir / "vision.jsonl")
    if not recs:
        return
    truth_p = run_dir / "truth.csv"
    truth: dict[tuple[int, int], dict] = {}
    if truth_p.exists():
        with open(truth_p) as f:
            truth = {(int(r.get("node_id") or 1), int(r["mcu_time_us"])): r for r in csv.DictReader(f)}
    shown: dict[tuple[int, int], float] = {}  # (node, MCU time) -> eq5 truth of that camera frame
    for p in sorted(run_dir.glob("camera_truth*.jsonl")):
        node = int(p.stem.split("_node")[1]) if "_node" in p.stem else None
        for t in _read_jsonl(p):
            if t.get("eq5_sinkage_mm") is None:
                continue
            n = node if node is not None else _first_node(recs)
            shown[(n, mcu_clock_start_us + int(round(float(t["capture_time_s"]) * 1e6)))] = float(t["eq5_sinkage_mm"])
    t0 = min((t for _, t in truth), default=0)
    fused = {(int(m.get("node") or 1), int(m["mcu_time_us"])): m["sinkage_mm"] for m in estimates or ()
             if m.get("msg") == "FUSED" and m.get("sinkage_mm") is not None}
    errs, errs_shown = [], []
    at_frames: dict[str, list[float]] = {"vision": [], "fused": []}  # the same frames, both with a fused value
    held: dict[int, list[tuple[int, float]]] = {}  # node -> (capture time, sinkage), measured results
    per_sec: dict[str, list[float]] = {}
    per_node: dict[int, dict[str, list[float]]] = {}
    reasons: dict[str, int] = {}
    measured = 0
    for r in recs:
        node, t_us = r.get("node"), r.get("capture_time_us")
        v = r.get("sinkage_mm")
        if v is None:
            key = (r.get("reason") or "?").split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
            continue
        measured += 1
        if node is None or t_us is None:
            continue
        pn = per_node.setdefault(int(node), {"true": [], "shown": [], "held": []})
        held.setdefault(int(node), []).append((int(t_us), float(v)))
        row = truth.get((int(node), int(t_us)))
        if row is not None and (int(t_us) - t0) / 1e6 >= CONVERGENCE_S:
            e = float(v) - float(row["sinkage_mm"])
            errs.append(e)
            pn["true"].append(e)
            if row.get("section"):
                per_sec.setdefault(row["section"], []).append(e)
            f = fused.get((int(node), int(t_us)))
            if f is not None:
                at_frames["vision"].append(e)
                at_frames["fused"].append(float(f) - float(row["sinkage_mm"]))
        s = shown.get((int(node), int(t_us)))
        if s is not None:
            errs_shown.append(float(v) - s)
            pn["shown"].append(float(v) - s)
    series, series_sec = _held_series(held, truth, t0, messages or (), per_node)
    result["sinkage_rmse_mm"]["vision"] = _rmse(series)
    result["sinkage_bias_mm"]["vision"] = _bias(series)
    result["sinkage_rmse_mm"]["vision_at_frames"] = _rmse(errs)
    result["sinkage_bias_mm"]["vision_at_frames"] = _bias(errs)
    result["sinkage_rmse_mm"]["fused_at_vision_frames"] = _rmse(at_frames["fused"])
    result["sinkage_bias_mm"]["fused_at_vision_frames"] = _bias(at_frames["fused"])
    result["vision_frames_compared"] = len(at_frames["fused"])  # frames with both vision and a fused estimate
    for sec in result.get("sections", []):
        e = per_sec.get(sec["name"], [])
        sec["sinkage_rmse_mm"]["vision"] = _rmse(series_sec.get(sec["name"], []))
        sec["sinkage_bias_mm"]["vision"] = _bias(series_sec.get(sec["name"], []))
        sec["sinkage_rmse_mm"]["vision_at_frames"] = _rmse(e)
        sec["sinkage_bias_mm"]["vision_at_frames"] = _bias(e)
        sec["vision_frames"] = len(e)
    result["vision"] = {
        "frames": len(recs), "measured": measured, "no_measurement": reasons,
        "rmse_vs_visible_mm": _rmse(errs_shown), "bias_vs_visible_mm": _bias(errs_shown),
        "per_node": {str(n): {"rmse_mm": _rmse(d["true"]), "rmse_50hz_mm": _rmse(d["held"]),
                              "rmse_vs_visible_mm": _rmse(d["shown"]), "frames": len(d["true"])}
                     for n, d in sorted(per_node.items())},
    }


def _held_series(held: dict[int, list[tuple[int, float]]], truth: dict[tuple[int, int], dict], t0: int,
                 messages, per_node: dict[int, dict[str, list[float]]]) -> tuple[list[float], dict[str, list[float]]]:
    """Vision as a 50 Hz series: at every decoded STATE frame after convergence, the newest measured result of its
    node captured at or before it (sample and hold from the capture time) minus the true sinkage."""
    times = {n: np.array(sorted(t for t, _ in v)) for n, v in held.items()}
    value = {n: dict(v) for n, v in held.items()}
    errs: list[float] = []
    per_sec: dict[str, list[float]] = {}
    for m in messages:
        if m.get("msg") != "STATE":
            continue
        node, t_us = int(m.get("node") or 1), int(m["mcu_time_us"])
        row = truth.get((node, t_us))
        if row is None or node not in times or (t_us - t0) / 1e6 < CONVERGENCE_S:
            continue
        j = int(np.searchsorted(times[node], t_us, side="right")) - 1
        if j < 0:
            continue
        e = value[node][int(times[node][j])] - float(row["sinkage_mm"])
        errs.append(e)
        per_node[node]["held"].append(e)
        if row.get("section"):
            per_sec.setdefault(row["section"], []).append(e)
    return errs, per_sec


def _first_node(recs: list[dict]) -> int:
    nodes = sorted({int(r["node"]) for r in recs if r.get("node") is not None})
    return nodes[0] if nodes else 1
