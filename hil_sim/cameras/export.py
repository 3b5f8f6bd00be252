"""Write a camera data set: PNG frames + one truth JSON sidecar (read back by host.sources.cameras).

    python -m hil_sim.cameras.export --kind wheelleg --condition glare --n 20 --out DIR [--shape heave]

Layout of DIR:
    frame_00000.png ...   8-bit BGR (wheelleg, rimmed) or 8-bit grey intensity (tof)
    depth_00000.png ...   tof only: uint16 depth in units of `depth_scale_mm` (0 = invalid)
    truth.json            {"format", "kind", "condition", "seed", "soil", "rate_hz", "camera": {...},
                           "depth_scale_mm", "frames": [{"index", "image", "depth", "capture_time_s",
                           "truth": {...}}]}
    handcheck.csv         wheelleg only: the frames as a rover team's hand-checked frames, for
                          `wheelsink fusion derive-gap` (host/fusion/derive_gap.py): image, theta_w_deg,
                          pitch_deg, sinkage_mm from the truth (the foot's true depth, the stance leg's angle)
    vision_calibration.json  wheelleg only: the VBDS calibration made from soil-free frames of this camera
                          (as `wheelsink run` makes it)
Frames are taken at the camera's rate (or --rate-hz) from the kind's default motion
(hil_sim.cameras.drive), starting at --t0.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hil_sim.cameras import KINDS, conditions, make_camera
from hil_sim.cameras.common import to_jsonable
from hil_sim.cameras.drive import default_drive

FORMAT = "wheelsink-camera-dataset/1"
DEPTH_SCALE_MM = 0.1


def export(kind: str, condition: str, n: int, out: Path, seed: int = 0, soil: str | None = None,
           rate_hz: float | None = None, t0_s: float = 0.0, drive_kwargs: dict[str, Any] | None = None,
           shape: str | None = None) -> Path:
    """Render n frames and write them with their truth; returns the sidecar path."""
    if n < 1:
        raise ValueError("n must be >= 1")
    kwargs: dict[str, Any] = {}
    if soil is not None:
        if kind == "tof":
            raise ValueError("--soil does not apply to the ToF camera")
        kwargs["soil"] = soil
    if shape is not None:
        if kind != "wheelleg":
            raise ValueError("--shape applies to the wheel-leg camera only")
        from hil_sim.cameras.wheelleg import soil_shape

        kwargs["shape"] = soil_shape(shape)
    cam = make_camera(kind, condition, seed, **kwargs)
    rate = float(rate_hz if rate_hz is not None else cam.p.rate_hz)
    if not rate > 0:
        raise ValueError("rate must be > 0")
    drive = default_drive(kind, **(drive_kwargs or {}))
    out.mkdir(parents=True, exist_ok=True)
    frames = []
    for i in range(n):
        t = t0_s + i / rate
        fr = cam.render(drive.state(t), i)
        name = f"frame_{i:05d}.png"
        entry: dict[str, Any] = {"index": i, "image": name, "capture_time_s": fr.truth.capture_time_s}
        if kind == "tof":
            if not cv2.imwrite(str(out / name), fr.intensity):
                raise OSError(f"cannot write {out / name}")
            dname = f"depth_{i:05d}.png"
            d16 = np.clip(np.rint(fr.depth_mm / DEPTH_SCALE_MM), 0, 65535).astype(np.uint16)
            if not cv2.imwrite(str(out / dname), d16):
                raise OSError(f"cannot write {out / dname}")
            entry["depth"] = dname
        else:
            if not cv2.imwrite(str(out / name), fr.image):
                raise OSError(f"cannot write {out / name}")
        entry["truth"] = to_jsonable(fr.truth)
        frames.append(entry)
    side = {
        "format": FORMAT, "kind": kind, "condition": condition, "seed": seed,
        "soil": getattr(getattr(cam, "soil", None), "name", None), "rate_hz": rate,
        "camera": to_jsonable(cam.calibration()),
        "depth_scale_mm": DEPTH_SCALE_MM if kind == "tof" else None,
        "frames": frames,
    }
    if kind == "wheelleg":
        side["shape"] = getattr(cam.shape, "profile", None)
        write_handcheck(out / "handcheck.csv", frames)
        from hil_sim.tools.run import wheelleg_sim_calibration
        from host.vision import calibration as C

        C.save(wheelleg_sim_calibration(seed), out / "vision_calibration.json")
    path = out / "truth.json"
    path.write_text(json.dumps(side, indent=1))
    return path


def write_handcheck(path: Path, frames: list[dict[str, Any]]) -> None:
    """The hand-check CSV of `wheelsink fusion derive-gap` from the frames' truth (stands in for manual measurement)."""
    import csv
    import math

    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["image", "theta_w_deg", "pitch_deg", "sinkage_mm"])
        for fr in frames:
            t = fr["truth"]
            w.writerow([fr["image"], f"{math.degrees(t['theta_w_rad']):.3f}", f"{math.degrees(t['pitch_rad']):.3f}",
                        f"{t['sinkage_mm']:.3f}"])


def save_examples(out_dir: Path, seed: int = 0, t_s: float = 1.3) -> list[Path]:
    """One PNG per kind and condition (ToF: intensity and a false-colour depth side by side)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for kind in KINDS:
        drive = default_drive(kind)
        for cond in conditions(kind):
            fr = make_camera(kind, cond, seed).render(drive.state(t_s), 0)
            if kind == "tof":
                d = fr.depth_mm
                valid = d > 0
                lo, hi = (float(d[valid].min()), float(d[valid].max())) if valid.any() else (0.0, 1.0)
                d8 = np.where(valid, (d - lo) / max(hi - lo, 1e-6) * 255, 0).astype(np.uint8)
                img = np.hstack([cv2.cvtColor(fr.intensity, cv2.COLOR_GRAY2BGR),
                                 cv2.applyColorMap(d8, cv2.COLORMAP_TURBO)])
                img = cv2.resize(img, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
            else:
                img = fr.image
            path = out_dir / f"{kind}_{cond}.png"
            if not cv2.imwrite(str(path), img):
                raise OSError(f"cannot write {path}")
            paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil_sim.cameras.export", description=__doc__.split("\n")[0])
    ap.add_argument("--kind", required=True, choices=KINDS)
    ap.add_argument("--condition", default="normal")
    ap.add_argument("--n", type=int, default=20, help="number of frames")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--soil", default=None, help="soil look (wheelleg, rimmed): ssc3, ssc2, es1, es3, regolith, firm")
    ap.add_argument("--shape", default=None,
                    help="wheelleg: the soil's profile around the foot (hil_sim.cameras.wheelleg.SOIL_SHAPES: "
                         "bulge-rut default, heave)")
    ap.add_argument("--rate-hz", type=float, default=None, help="frame rate (default: the camera's)")
    ap.add_argument("--t0", type=float, default=0.0, help="time of the first frame, s")
    ap.add_argument("--slip", type=float, default=None, help="tof: slip ratio 0..1 (default 0)")
    ap.add_argument("--sinkage", type=float, default=None, help="sinkage, mm (wheelleg: at midstance)")
    a = ap.parse_args(argv)
    known = conditions(a.kind)
    if a.condition not in known:
        ap.error(f"unknown condition {a.condition!r} for {a.kind}; known: {', '.join(known)}")
    dk: dict[str, Any] = {}
    if a.slip is not None:
        if a.kind != "tof":
            ap.error("--slip applies to --kind tof only")
        if not 0.0 <= a.slip < 1.0:
            ap.error("--slip must be in [0, 1)")
        dk["slip"] = a.slip
    if a.sinkage is not None:
        if not 0.0 <= a.sinkage <= 100.0:
            ap.error("--sinkage must be in [0, 100] mm")
        dk[{"wheelleg": "sinkage_mid_mm", "rimmed": "sinkage_mean_mm", "tof": "sinkage_mm"}[a.kind]] = a.sinkage
    try:
        path = export(a.kind, a.condition, a.n, a.out, a.seed, a.soil, a.rate_hz, a.t0, dk, a.shape)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {a.n} {a.kind}/{a.condition} frames and {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
