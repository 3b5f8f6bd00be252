"""`make bench` rows of the host's estimation (issue 10 "How well"), each against its baseline in the same run.

- Fusion on `flat-loose-ssc3` and `slope-ssc3` (node 1, which carries the camera): fused 50 Hz sinkage RMSE vs
  the better of IR-only and vision-only (target ratio ≤ 0.7), and the fused bias on every tilted section
  (target |bias| ≤ 0.5 mm). Vision comes from the daemon's vision stage (`vision.jsonl`) when the run has one;
  otherwise from a stand-in, labelled as such in the row: the camera frames' true sinkage + N(0, 1.6 mm)
  ([WL] Table 3), 5 Hz, delivered 0.3 s after capture, run through the same fusion code off line.
- Cross slope on `cross-slope-ssc3` (±5°), node 1, without a camera and with it: the fused bias on each cross-slope
  section vs IR alone in the same run (the cross-slope state c from the body roll, host/fusion/README.md).
- Trafficability on `soil-tour`: MODEL.json fitted by `calibrate-traffic` on one seed, scored on another
  (held out): ηd RMSE and class accuracy vs Eq. 11 with the paper's Table 6 row on the same cycles.
- Vision gap g(θW) by the host procedure (`wheelsink fusion derive-gap`, host/fusion/derive_gap.py) on a data set's
  hand-check frames (`hil_sim.cameras.export`: the truth stands in for manual measurement): (a) on a world the
  built-in table was not derived on (`VARIED_CAMERA`: heave soil profile, regolith look, shadow), its largest
  knot error against the fit on that world's Eq. 5 truth vs DEFAULT_GAP's; (b) the flat-loose-ssc3 fused ratio
  on that world with its own g; (c) the same run with DEFAULT_GAP; and the default world's fused ratio with g
  from its own hand-check frames instead of the built-in table.
- Latency frame read → fused estimate out, p99, in a `--realtime` run with two wheels (target 2 ms), and the
  fusion's share of one core.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from hil_sim.runner import SimOptions
from hil_sim.tools.run import run_scenario
from hil_sim.tools.score import score
from host.fusion.replay import VISION_DELAY_S, replay
from host.fusion.vision_gap import DEFAULT_GAP, VisionGapModel
from host.traffic.calibrate import calibrate
from host.traffic.classify import classify_series
from host.traffic.stage import TrafficStage

VISION_SD_MM = 1.6
# a world the built-in vision gap was not derived on: another soil profile around the foot, soil look and light
VARIED_CAMERA = "wheelleg:shadow:soil=regolith:shape=heave"


def _jsonl(p: Path) -> list[dict]:
    return [json.loads(x) for x in p.read_text().splitlines() if x.strip()] if p.exists() else []


def _rms(e) -> float | None:
    a = np.asarray(e, dtype=float)
    a = a[np.isfinite(a)]
    return None if a.size == 0 else float(np.sqrt(np.mean(a ** 2)))


def _vision_records(run: Path, seed: int) -> tuple[list[dict], str]:
    real = []
    for v in _jsonl(run / "vision.jsonl"):
        cap = v.get("capture_us", v.get("capture_time_us"))
        if v.get("node") is not None and cap is not None:
            real.append({**v, "capture_us": int(cap)})
    if real:
        return real, f"daemon vision stage, replayed {VISION_DELAY_S} s late"
    rng = np.random.default_rng([seed, 0x715])
    out = []
    for t in _jsonl(run / "camera_truth.jsonl"):
        if t.get("capture_time_s") is None or t.get("sinkage_mm") is None:
            continue
        out.append({"node": 1, "capture_us": int(round(t["capture_time_s"] * 1e6)),
                    "sinkage_mm": float(t["sinkage_mm"]) + rng.normal(0.0, VISION_SD_MM), "quality": 1.0})
    return out, f"stand-in: camera truth + N(0, {VISION_SD_MM} mm), {VISION_DELAY_S} s late"


def fusion_case(scenario: str, duration_s: float, work: Path, seed: int = 3, camera: str = "wheelleg:normal",
                name: str | None = None) -> dict:
    run = work / (name or scenario)
    run_scenario(scenario, run, duration_s, SimOptions(seed=seed), camera=camera)
    out = fusion_errors(run, seed)
    online = score(run)
    out["vision_live"] = (online.get("fusion") or {}).get("vision", {}).get("1")
    out["fused_online_ir_only"] = (online["fusion"]["per_node"]["1"]["sinkage_rmse_mm"]
                                   if online.get("fusion") else None)
    out["run"] = run
    return out


def fusion_errors(run: Path, seed: int = 3, vision_gap: VisionGapModel | None = DEFAULT_GAP) -> dict:
    """Node 1's 50 Hz IR, vision (sample and hold) and fused RMSE against the truth, the run's vision replayed
    through the fusion with `vision_gap` (none in the run: IR only); the fused and IR bias per tilted section
    (a slope or a cross slope, sim_summary.json)."""
    msgs = [m for m in _jsonl(run / "messages.jsonl") if m.get("msg") in ("STATE", "STANCE_EVENT")]
    vision, vsrc = _vision_records(run, seed)
    steps, _, filters = replay(msgs, vision, delay_s=VISION_DELAY_S, vision_gap=vision_gap)
    st = filters[1].stats() if 1 in filters else {}
    gated = {"vision": st.get("vision_rejected_gate", 0), "vision_jumps": st.get("vision_gate_jumps", 0),
             "ir": st.get("ir_rejected", {}).get("innovation", 0), "ir_jumps": st.get("ir_gate_jumps", 0)}
    with open(run / "truth.csv") as f:
        truth = {int(r["mcu_time_us"]): r for r in csv.DictReader(f) if int(r["node_id"]) == 1}
    fused = {s["mcu_time_us"]: s["sinkage_mm"] for s in steps if s["node"] == 1}
    own = [v for v in vision if v.get("node") == 1 and v.get("sinkage_mm") is not None]
    vt = np.array(sorted(v["capture_us"] for v in own))
    vz = {v["capture_us"]: v["sinkage_mm"] for v in own}
    e_ir, e_v, e_f, sec = [], [], [], []
    for m in msgs:
        if m["msg"] != "STATE" or m.get("node") != 1 or m["mcu_time_us"] < 2e6:
            continue
        r = truth.get(m["mcu_time_us"])
        if r is None:
            continue
        z = float(r["sinkage_mm"])
        e_ir.append(m["ir_sinkage_mm"] - z)
        e_f.append(fused[m["mcu_time_us"]] - z)
        j = np.searchsorted(vt, m["mcu_time_us"], side="right") - 1  # the 50 Hz vision series (sample and hold)
        e_v.append(vz[int(vt[j])] - z if j >= 0 else math.nan)
        sec.append((r["section"], float(r["slope_deg"])))
    sec_names = {s for s, slope in sec if slope != 0}
    summary_p = run / "sim_summary.json"
    if summary_p.exists():
        sec_names |= {x["name"] for x in json.loads(summary_p.read_text()).get("sections") or ()
                      if x.get("cross_slope_deg")}
    bias = {}
    for name in sorted(sec_names):
        sel = [i for i, (s, _) in enumerate(sec) if s == name]
        bias[name] = {"fused": float(np.mean([e_f[i] for i in sel])), "ir": float(np.mean([e_ir[i] for i in sel]))}
    return {"ir": _rms(e_ir), "vision": _rms(e_v), "fused": _rms(e_f), "fused_bias": float(np.mean(e_f)),
            "vision_source": vsrc, "tilted_bias_mm": bias, "gated": gated}


def cross_slope_rows(work: Path, duration_s: float, seed: int = 3) -> list[dict]:
    """`cross-slope-ssc3` (±5° cross slopes), node 1, once without a camera (IR only: the cross-slope state from the
    body roll alone) and once with it: the fused bias on each cross-slope section vs IR alone in the same run."""
    rows = []
    for label, camera in (("IR only", None), ("camera", "wheelleg:normal")):
        run = work / f"cross-slope-ssc3-{'ir' if camera is None else 'camera'}"
        run_scenario("cross-slope-ssc3", run, duration_s, SimOptions(seed=seed), camera=camera, mcap=False)
        f = fusion_errors(run, seed)
        rows.append({"name": f"fusion.cross-slope-ssc3.sinkage_rmse_mm (node 1, {label})", "value": f["fused"],
                     "unit": "mm", "baseline": f"IR alone in the same run {f['ir']:.2f}"
                     + ("" if f["vision"] is None else f", vision-only {f['vision']:.2f}"),
                     "baseline_value": f["ir"], "ratio": f["fused"] / f["ir"], "higher_is_better": False})
        for name, b in f["tilted_bias_mm"].items():
            rows.append({"name": f"fusion.cross-slope-ssc3.{name}.sinkage_bias_mm (node 1, {label})",
                         "value": b["fused"], "unit": "mm", "baseline": f"IR alone in the same run {b['ir']:+.2f} mm",
                         "baseline_value": b["ir"], "ratio": abs(b["fused"]) / abs(b["ir"]),
                         "higher_is_better": False})
    return rows


def handcheck_gap(work: Path, name: str, condition: str, soil: str | None, shape: str | None,
                  n: int = 150, seed: int = 100) -> tuple[VisionGapModel, VisionGapModel]:
    """(g by `wheelsink fusion derive-gap` on a hand-check data set of this world, g fitted on the same frames'
    Eq. 5 truth: the renderer's exact interface, no image processing). 45 mm deep (loose SSC-3), 5 Hz."""
    from hil_sim.cameras.export import export
    from host.fusion.vision_gap import fit_vision_gap

    ds = work / f"handcheck-{name}"
    side = json.loads(export("wheelleg", condition, n, ds, seed=seed, soil=soil, shape=shape,
                             drive_kwargs={"sinkage_mid_mm": 45.0}).read_text())
    gap = work / f"gap-{name}.json"
    with open(work / f"derive-gap-{name}.txt", "w") as log:  # the command's summary, kept beside the table
        rc = subprocess.run([sys.executable, "-m", "host.cli", "fusion", "derive-gap", str(ds / "handcheck.csv"),
                             "--calib", str(ds / "vision_calibration.json"), "--out", str(gap)],
                            stdout=log, stderr=subprocess.STDOUT, timeout=600).returncode
    if rc:
        raise RuntimeError(f"wheelsink fusion derive-gap failed on {ds} (status {rc}): {work}/derive-gap-{name}.txt")
    fr = side["frames"]
    truth = fit_vision_gap([f["truth"]["theta_w_rad"] for f in fr], [f["truth"]["sinkage_mm"] for f in fr],
                           [f["truth"]["eq5_sinkage_mm"] for f in fr])
    return VisionGapModel.load(gap), truth


def gap_rows(work: Path, duration_s: float, default_run: Path) -> list[dict]:
    rows = []
    own, truth = handcheck_gap(work, "varied", "shadow", "regolith", "heave")
    err = float(np.max(np.abs(np.subtract(own.rel_gap, truth.rel_gap))))
    err_default = float(np.max(np.abs(np.subtract(DEFAULT_GAP.rel_gap, truth.rel_gap))))
    rows.append({"name": f"vision_gap.varied.max_knot_error (derive-gap on {own.provenance['frames_used']} hand-check "
                         f"frames of {VARIED_CAMERA} vs its Eq. 5 truth fit)",
                 "value": err, "unit": "1 (of sinkage)", "baseline": f"DEFAULT_GAP's {err_default:.3f}",
                 "baseline_value": err_default, "ratio": err / err_default, "higher_is_better": False})
    varied = fusion_case("flat-loose-ssc3", duration_s, work, camera=VARIED_CAMERA, name="flat-loose-ssc3-varied")
    for label, g in (("its own derive-gap g", own), ("DEFAULT_GAP", DEFAULT_GAP), ("no gap model", None)):
        f = fusion_errors(varied["run"], vision_gap=g)
        better = min(f["ir"], f["vision"])
        rows.append({"name": f"fusion.flat-loose-ssc3.varied-world.sinkage_rmse_mm (node 1, {VARIED_CAMERA}, "
                             f"{label})", "value": f["fused"], "unit": "mm",
                     "baseline": f"better of IR-only {f['ir']:.2f} / vision-only {f['vision']:.2f} (target ratio 0.7); "
                                 f"fused bias {f['fused_bias']:+.2f} mm",
                     "baseline_value": better, "ratio": f["fused"] / better, "higher_is_better": False})
    mine, _ = handcheck_gap(work, "default", "normal", None, None)
    f = fusion_errors(default_run, vision_gap=mine)
    better = min(f["ir"], f["vision"])
    diff = float(np.max(np.abs(np.subtract(mine.rel_gap, DEFAULT_GAP.rel_gap))))
    rows.append({"name": "fusion.flat-loose-ssc3.sinkage_rmse_mm (node 1, wheelleg:normal, g by derive-gap on "
                         "hand-check frames instead of DEFAULT_GAP)", "value": f["fused"], "unit": "mm",
                 "baseline": f"better of IR-only {f['ir']:.2f} / vision-only {f['vision']:.2f} (target ratio 0.7); "
                             f"largest knot difference to DEFAULT_GAP {diff:.3f}",
                 "baseline_value": better, "ratio": f["fused"] / better, "higher_is_better": False})
    return rows


def traffic_case(work: Path, duration_s: float = 80.0) -> dict:
    cal, test = work / "tour-cal", work / "tour-test"
    run_scenario("soil-tour", cal, duration_s, SimOptions(seed=11))
    model = calibrate([cal])
    model_p = work / "traffic_model.json"
    model_p.write_text(json.dumps(model))
    run_scenario("soil-tour", test, duration_s, SimOptions(seed=12), traffic_model=model_p)
    s = score(test)
    # baseline: Eq. 11 with Table 6's row, on the same fused cycles
    est = _jsonl(test / "estimates.jsonl")
    with open(test / "truth_midstance.csv") as f:
        mid = list(csv.DictReader(f))
    errs, hits = [], []
    for node in sorted({int(r["node_id"]) for r in mid}):
        rows = sorted((r for r in mid if int(r["node_id"]) == node), key=lambda r: int(r["mcu_time_us"]))
        true_cls = dict(zip((int(r["mcu_time_us"]) for r in rows),
                            classify_series([float(r["sinkage_mm"]) for r in rows], [float(r["eta_d"]) for r in rows]),
                            strict=True))
        stage = TrafficStage(node)
        for c in (m for m in est if m.get("msg") == "FUSED_CYCLE" and m.get("node") == node):
            r = min(rows, key=lambda r: abs(int(r["mcu_time_us"]) - c["midstance_time_us"]))
            if abs(int(r["mcu_time_us"]) - c["midstance_time_us"]) > 500_000:
                continue
            t = stage.on_cycle(c)
            errs.append(t["eta_d"] - float(r["eta_d"]))
            hits.append(t["class"] == true_cls[int(r["mcu_time_us"])])
    return {"eta_rmse": s["traffic"]["eta_rmse"], "class_accuracy": s["traffic"]["class_accuracy"],
            "cycles": s["traffic"]["cycles"], "table6_eta_rmse": _rms(errs),
            "table6_class_accuracy": float(np.mean(hits)) if hits else None,
            "model": {k: model["empirical"][k] for k in ("ca", "cb_per_mm", "r2")}}


def latency_case(work: Path, seconds: float) -> dict:
    run = work / "realtime"
    t0 = time.process_time()
    w0 = time.monotonic()
    run_scenario("soil-tour", run, seconds, SimOptions(seed=5, realtime=True))
    wall = time.monotonic() - w0
    stats = json.loads((run / "daemon_stats.json").read_text())
    lat = stats["estimation"]["latency_ms"]
    # the fusion's own cost per frame, off line on the same frames (one thread, nothing else running)
    msgs = [m for m in _jsonl(run / "messages.jsonl") if m.get("msg") in ("STATE", "STANCE_EVENT")]
    c0 = time.perf_counter()
    replay(msgs)
    per_frame_ms = (time.perf_counter() - c0) * 1e3 / max(1, sum(m["msg"] == "STATE" for m in msgs))
    return {"p50_ms": lat["p50"], "p99_ms": lat["p99"], "frames": lat["n"], "wall_s": wall,
            "process_p99_ms": stats["estimation"]["process_ms"]["p99"],
            "process_cpu_s": time.process_time() - t0, "fusion_ms_per_frame": per_frame_ms,
            "fusion_core_share_2_wheels": per_frame_ms * 100 / 1e3}


def estimation_rows(work: Path, quick: bool = False) -> list[dict]:
    rows = []
    runs = {}
    for scen, dur in (("flat-loose-ssc3", 20 if quick else 40), ("slope-ssc3", 56)):
        f = fusion_case(scen, dur, work)
        runs[scen] = f["run"]
        better = min(x for x in (f["ir"], f["vision"]) if x is not None)
        rows.append({"name": f"fusion.{scen}.sinkage_rmse_mm (node 1, vision {f['vision_source']})",
                     "value": f["fused"], "unit": "mm",
                     "baseline": f"better of IR-only {f['ir']:.2f} / vision-only {f['vision']:.2f} (target ratio 0.7); "
                                 f"innovation gate: {f['gated']['vision']} vision results, {f['gated']['ir']} IR "
                                 f"frames left out, {f['gated']['vision_jumps'] + f['gated']['ir_jumps']} runs taken "
                                 "as jumps",
                     "baseline_value": better, "ratio": f["fused"] / better, "higher_is_better": False})
        live = f["vision_live"]
        if live and live.get("vision_applied") is not None:
            n = live["vision_applied"] + live["vision_too_old"]
            lat = (live.get("vision_latency_s") or {}).get("max")
            rows.append({"name": f"fusion.{scen}.vision_dropped_fraction (node 1, live daemon run, {n} results)",
                         "value": live["vision_too_old"] / max(1, n), "unit": "1",
                         "baseline": f"history grew to {live['history_s']} s (3-10 s) for a max latency of {lat} s",
                         "baseline_value": None, "ratio": None, "higher_is_better": False})
        for name, b in f["tilted_bias_mm"].items():
            rows.append({"name": f"fusion.{scen}.{name}.sinkage_bias_mm (node 1)", "value": b["fused"], "unit": "mm",
                         "baseline": f"IR-only bias {b['ir']:+.2f} mm; target |bias| <= 0.5", "baseline_value": 0.5,
                         "ratio": abs(b["fused"]) / 0.5, "higher_is_better": False})
    rows += gap_rows(work, 20 if quick else 40, runs["flat-loose-ssc3"])
    rows += cross_slope_rows(work, 32 if quick else 60)
    t = traffic_case(work, 60 if quick else 80)  # the fit needs SSC-2 and SSC-3 (from 45 s on soil-tour)
    rows.append({"name": f"traffic.soil-tour.eta_rmse (held-out seed, {t['cycles']} cycles, fitted model)",
                 "value": t["eta_rmse"], "unit": "1", "baseline": "Eq. 11 with Table 6 (50 kg, R 15 cm); target 0.05",
                 "baseline_value": t["table6_eta_rmse"], "ratio": t["eta_rmse"] / t["table6_eta_rmse"],
                 "higher_is_better": False})
    rows.append({"name": "traffic.soil-tour.class_accuracy (held-out seed)", "value": t["class_accuracy"],
                 "unit": "1", "baseline": "Eq. 11 with Table 6; target 0.95",
                 "baseline_value": t["table6_class_accuracy"],
                 "ratio": t["class_accuracy"] / t["table6_class_accuracy"] if t["table6_class_accuracy"] else None,
                 "higher_is_better": True})
    lat = latency_case(work, 10 if quick else 20)
    rows.append({"name": f"latency.frame_to_fused_ms.p99 (--realtime, 2 wheels, {lat['frames']} frames)",
                 "value": lat["p99_ms"], "unit": "ms",
                 "baseline": f"target 2 ms (p50 {lat['p50_ms']:.3f} ms; fusion+traffic alone p99 "
                             f"{lat['process_p99_ms']:.3f} ms)",
                 "baseline_value": 2.0, "ratio": lat["p99_ms"] / 2.0, "higher_is_better": False})
    rows.append({"name": "fusion.core_share (2 wheels x 50 Hz, fusion + traffic, off line)",
                 "value": lat["fusion_core_share_2_wheels"], "unit": "core",
                 "baseline": f"one core ({lat['fusion_ms_per_frame']:.3f} ms per frame)", "baseline_value": 1.0,
                 "ratio": lat["fusion_core_share_2_wheels"], "higher_is_better": False})
    return rows
