"""Score of the daemon's estimation stages (FUSED, FUSED_CYCLE, TRAFFIC records) against the simulator's truth.

Fills `sinkage_rmse_mm.fused`, `sinkage_bias_mm.fused` (whole run and per section), `midstance.rmse_mm.fused`,
`traffic.eta_rmse` (ηd as a fraction, per cycle), `traffic.class_accuracy` (against the class the same rule
gives on the true midstance sinkage and the true ηd), `latency_ms.p50/p99` (telemetry frame read → fused
estimate out, from the FUSED records), plus `fusion.per_node` (IR and fused side by side per wheel).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from host.traffic.classify import classify_series

CONVERGENCE_S = 2.0
MIDSTANCE_MATCH_US = 500_000


def _rmse(e: list[float] | np.ndarray) -> float | None:
    a = np.asarray(e, dtype=float)
    a = a[np.isfinite(a)]
    return None if a.size == 0 else float(np.sqrt(np.mean(a ** 2)))


def _bias(e: list[float] | np.ndarray) -> float | None:
    a = np.asarray(e, dtype=float)
    a = a[np.isfinite(a)]
    return None if a.size == 0 else float(np.mean(a))


def fill_estimation(result: dict, run_dir: Path, estimates: list[dict], messages: list[dict]) -> None:
    """estimates: the records of estimates.jsonl; messages: those of messages.jsonl (the IR side by side)."""
    fused = [m for m in estimates if m.get("msg") == "FUSED"]
    cycles = [m for m in estimates if m.get("msg") == "FUSED_CYCLE"]
    traffic = [m for m in estimates if m.get("msg") == "TRAFFIC"]
    lat = [m["latency_ms"] for m in fused if m.get("latency_ms") is not None]
    if lat:
        result["latency_ms"] = {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                                "max": float(np.max(lat)), "frames": len(lat)}
    truth_p, mid_p = run_dir / "truth.csv", run_dir / "truth_midstance.csv"
    if fused and truth_p.exists():
        _score_steps(result, truth_p, fused, messages)
    if (cycles or traffic) and mid_p.exists():
        with open(mid_p) as f:
            mid = list(csv.DictReader(f))
        _score_cycles(result, mid, cycles, traffic)
    _vision_delivery(result, run_dir / "daemon_stats.json")


def _vision_delivery(result: dict, stats_p: Path) -> None:
    """`fusion.vision` per wheel: vision results applied / dropped as older than the history, the history it grew
    to and the observed latency (the daemon's own counters)."""
    try:
        fusion = json.loads(stats_p.read_text())["estimation"]["fusion"]
    except (OSError, ValueError, KeyError, TypeError):
        return
    out = {}
    for wheel, st in fusion.items():
        if not isinstance(st, dict) or "vision_applied" not in st:
            continue
        out[str(st.get("node", wheel))] = {k: st.get(k) for k in ("vision_applied", "vision_too_old",
                                                                  "vision_rejected_gate", "vision_gate_jumps",
                                                                  "history_s", "vision_latency_s")}
    if out:
        result.setdefault("fusion", {})["vision"] = out


def _score_steps(result: dict, truth_p: Path, fused: list[dict], messages: list[dict]) -> None:
    with open(truth_p) as f:
        truth = {(int(r.get("node_id") or 1), int(r["mcu_time_us"])): r for r in csv.DictReader(f)}
    t0 = min(t for _, t in truth) if truth else 0
    ir = {(m.get("node") or 1, m["mcu_time_us"]): m.get("ir_sinkage_mm") for m in messages if m.get("msg") == "STATE"}
    per_sec: dict[str, list[float]] = {}
    per_node: dict[int, dict[str, list[float]]] = {}
    errs = []
    for m in fused:
        key = (m.get("node") or 1, m["mcu_time_us"])
        r = truth.get(key)
        if r is None or (key[1] - t0) / 1e6 < CONVERGENCE_S or m.get("sinkage_mm") is None:
            continue
        z = float(r["sinkage_mm"])
        e = m["sinkage_mm"] - z
        errs.append(e)
        per_sec.setdefault(r.get("section", ""), []).append(e)
        pn = per_node.setdefault(key[0], {"fused": [], "ir": []})
        pn["fused"].append(e)
        v = ir.get(key)
        pn["ir"].append(np.nan if v is None else v - z)
    result["sinkage_rmse_mm"]["fused"] = _rmse(errs)
    result["sinkage_bias_mm"]["fused"] = _bias(errs)
    for sec in result.get("sections", []):
        e = per_sec.get(sec["name"])
        if e:
            sec["sinkage_rmse_mm"]["fused"] = _rmse(e)
            sec["sinkage_bias_mm"]["fused"] = _bias(e)
    result["fusion"] = {"per_node": {str(n): {"samples": len(d["fused"]),
                                              "sinkage_rmse_mm": {"ir": _rmse(d["ir"]), "fused": _rmse(d["fused"])},
                                              "sinkage_bias_mm": {"ir": _bias(d["ir"]), "fused": _bias(d["fused"])}}
                                     for n, d in sorted(per_node.items())}}


def _match(mid_rows: list[dict], node: int, t_us: int) -> dict | None:
    best = None
    for r in mid_rows:
        if int(r.get("node_id") or 1) != node:
            continue
        d = abs(int(r["mcu_time_us"]) - t_us)
        if d <= MIDSTANCE_MATCH_US and (best is None or d < best[0]):
            best = (d, r)
    return None if best is None else best[1]


def _score_cycles(result: dict, mid: list[dict], cycles: list[dict], traffic: list[dict]) -> None:
    errs = [m["sinkage_mm"] - float(r["sinkage_mm"]) for m in cycles
            if (r := _match(mid, m.get("node") or 1, m["midstance_time_us"])) is not None]
    if errs and isinstance(result.get("midstance"), dict):
        result["midstance"].setdefault("rmse_mm", {})["fused"] = _rmse(errs)
        result["midstance"].setdefault("bias_mm", {})["fused"] = _bias(errs)
    if not traffic:
        return
    # the class the same rule gives on the truth, per node in time order
    true_class: dict[tuple[int, int], str] = {}
    for node in sorted({int(r.get("node_id") or 1) for r in mid}):
        rows = sorted((r for r in mid if int(r.get("node_id") or 1) == node), key=lambda r: int(r["mcu_time_us"]))
        classes = classify_series([float(r["sinkage_mm"]) for r in rows], [float(r["eta_d"]) for r in rows])
        for r, c in zip(rows, classes, strict=True):
            true_class[(node, int(r["mcu_time_us"]))] = c
    eta_err, hits, per_soil = [], [], {}
    for m in traffic:
        node = m.get("node") or 1
        r = _match(mid, node, m["midstance_time_us"])
        if r is None:
            continue
        e = m["eta_d"] - float(r["eta_d"])
        eta_err.append(e)
        hits.append(m["class"] == true_class[(node, int(r["mcu_time_us"]))])
        s = per_soil.setdefault(r.get("soil", ""), {"eta": [], "hits": []})
        s["eta"].append(e)
        s["hits"].append(hits[-1])
    result["traffic"] = {
        "eta_rmse": _rmse(eta_err), "class_accuracy": float(np.mean(hits)) if hits else None,
        "cycles": len(hits), "model": traffic[0].get("eta_source"),
        "per_soil": {k: {"cycles": len(v["hits"]), "eta_rmse": _rmse(v["eta"]), "eta_bias": _bias(v["eta"]),
                         "class_accuracy": float(np.mean(v["hits"]))} for k, v in sorted(per_soil.items())},
    }
