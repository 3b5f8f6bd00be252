"""The camera frames of a finished `wheelsink run --camera ...`, rendered again from the run's own records.

A run does not store its frames (5 Hz x 800x600 per wheel). They are deterministic: the renderer's seed is
the run's seed + the wheel's position (hil_sim/tools/run.py), the frame index is the capture's
(camera_truth*.jsonl), and the scene is the world's state at the capture (truth.csv: shaft angle, pitch,
sinkage, hub x, terrain pitch, rounded there to 7 / 4 decimals: the frame is the run's to that rounding;
the re-rendered `eq5_sinkage_mm` is printed beside the logged one). The vision stage's pitch is the
node's STATE pitch at the capture (messages.jsonl), as in the run.

    python -m hil_sim.tools.camera_frames RUN_DIR --out DIR [--deviating MM | --at T [--at T ...]]
        [--node N] [--debug]

writes DIR/node<N>_t<T>.png per frame, DIR/calibration.json (the run's vision calibration), and
DIR/frames.jsonl (per frame: node, capture time, index, STATE pitch, the logged and the re-rendered
truth, the run's vision result and, with --debug, the result measured again here with the debug
pictures DIR/node<N>_t<T>_<stage>.png). `--deviating MM` (the default, 2 mm) picks the frames whose
logged vision result is more than MM from what the image shows; then e.g.
`wheelsink vision measure --calib DIR/calibration.json --pitch-deg P --debug DBG DIR/node1_t39.4.png`.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2


def _jsonl(p: Path) -> list[dict]:
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()] if p.exists() else []


def frames(run: Path, out: Path, at_s: list[float] | None = None, deviating_mm: float = 2.0,
           node: int | None = None, debug: bool = False) -> list[dict]:
    from hil_sim.cameras import make_camera, parse_camera_spec
    from hil_sim.cameras.drive import wheelleg_state_from_truth
    from hil_sim.tools.run import wheelleg_sim_calibration
    from host.vision import wheelleg as W

    sim = json.loads((run / "sim_summary.json").read_text())
    cams = json.loads((run / "camera_summary.json").read_text())["cameras"]
    seed = int(sim["seed"])
    clock0 = int(sim.get("mcu_clock_start_us") or 0)
    out.mkdir(parents=True, exist_ok=True)
    cal_doc = wheelleg_sim_calibration(seed)
    (out / "calibration.json").write_text(json.dumps(cal_doc, indent=1) + "\n")
    cal = W.WheelLegCalibration.from_json(cal_doc)
    vision = {(int(v["node"]), round(float(v["capture_time_s"]), 3)): v for v in _jsonl(run / "vision.jsonl")}
    truth_rows: dict[tuple[int, int], dict] = {}
    with open(run / "truth.csv") as f:
        for r in csv.DictReader(f):
            truth_rows[(int(r["node_id"]), int(r["mcu_time_us"]))] = r
    pitch = {(int(m["node"]), int(m["mcu_time_us"])): float(m["pitch_rad"]) for m in _jsonl(run / "messages.jsonl")
             if m.get("msg") == "STATE"}
    done = []
    for i, c in enumerate(cams):
        nid = int(c["node_id"])
        if node is not None and nid != node:
            continue
        kind, condition, kwargs = parse_camera_spec(c["spec"])
        cam = make_camera(kind, condition, seed + i, **kwargs)
        suffix = "" if i == 0 else f"_node{nid}"
        for t in _jsonl(run / f"camera_truth{suffix}.jsonl"):
            ts = round(float(t["capture_time_s"]), 3)
            v = vision.get((nid, ts))
            if at_s is not None:
                if not any(abs(ts - a) < 1e-6 for a in at_s):
                    continue
            elif v is None or v.get("sinkage_mm") is None or t.get("eq5_sinkage_mm") is None or abs(
                    float(v["sinkage_mm"]) - float(t["eq5_sinkage_mm"])) <= deviating_mm:
                continue
            t_us = clock0 + int(round(ts * 1e6))
            r = truth_rows.get((nid, t_us))
            if r is None:
                print(f"node {nid} t={ts} s: no truth.csv row at {t_us} us", file=sys.stderr)
                continue
            st = wheelleg_state_from_truth(SimpleNamespace(
                t_s=float(r["t_s"]), shaft_angle_rad=float(r["shaft_angle_rad"]), pitch_rad=float(r["pitch_rad"]),
                sinkage_mm=float(r["sinkage_mm"]), hub_x_mm=float(r["hub_x_mm"]),
                terrain_pitch_rad=float(r.get("terrain_pitch_rad") or 0.0)))
            fr = cam.render(st, int(t["index"]))
            stem = f"node{nid}_t{ts:.1f}"
            cv2.imwrite(str(out / f"{stem}.png"), fr.image)
            p = pitch.get((nid, t_us), 0.0)
            rec = {"file": f"{stem}.png", "node": nid, "capture_time_s": ts, "index": int(t["index"]),
                   "state_pitch_deg": round(math.degrees(p), 6), "eq5_sinkage_mm_logged": t.get("eq5_sinkage_mm"),
                   "eq5_sinkage_mm_rerendered": fr.truth.eq5_sinkage_mm,
                   "run_vision": None if v is None else {k: v.get(k) for k in ("sinkage_mm", "quality", "reason")}}
            if debug:
                pics: dict = {}
                res = W.measure(fr.image, cal, pitch_rad=p, debug=pics)
                for name, im in pics.items():
                    cv2.imwrite(str(out / f"{stem}_{name}.png"), im)
                rec["measured_now"] = {"sinkage_mm": res.sinkage_mm, "quality": res.quality, "reason": res.reason,
                                       **(res.extra or {})}
            done.append(rec)
    with open(out / "frames.jsonl", "w") as f:
        for rec in done:
            f.write(json.dumps(rec) + "\n")
    return done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil_sim.tools.camera_frames", description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="the run's --out directory (with --camera)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--at", type=float, action="append", metavar="T", help="capture time, s (repeatable)")
    ap.add_argument("--deviating", type=float, default=2.0, metavar="MM",
                    help="without --at: the frames whose logged result is > MM from eq5_sinkage_mm (default 2)")
    ap.add_argument("--node", type=int, help="this wheel only")
    ap.add_argument("--debug", action="store_true", help="measure again here and write the debug pictures")
    a = ap.parse_args(argv)
    for p in ("sim_summary.json", "camera_summary.json", "truth.csv"):
        if not (a.run / p).exists():
            print(f"{a.run}: no {p} (a `wheelsink run --camera ...` output directory?)", file=sys.stderr)
            return 2
    for rec in frames(a.run, a.out, a.at, a.deviating, a.node, a.debug):
        print(json.dumps(rec))
    return 0


if __name__ == "__main__":
    sys.exit(main())
