"""`wheelsink vision calibrate | measure | slip`: the vision library on image files (forms in README.md).

`measure` prints one JSON object per image, in the order given, on stdout and nothing else there;
an image that gives no measurement prints `"sinkage_mm": null` with its `reason`. Errors about the
command itself (a bad option, a calibration that cannot be made) go to stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

from host.cli import Command

WHEELLEG = ("vbds", "vbss")
RIMMED = ("ncut", "otsu", "kmeans")
METHODS = WHEELLEG + RIMMED + ("tof",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", required=True)
    c = sub.add_parser("calibrate", help="make a calibration file from zero-sinkage images / point pairs")
    c.add_argument("--method", required=True, choices=METHODS)
    c.add_argument("--out", required=True, help="calibration file to write (JSON)")
    c.add_argument("--mm-per-px", type=float, help="wheel-legs: mm per pixel in the leg plane (rpx2mm)")
    c.add_argument("--leg-angles", help="wheel-legs: CSV, one row per image: DEG, or FILE,DEG")
    c.add_argument("--wheel-radius-mm", type=float, help="rimmed: tyre radius R")
    c.add_argument("--rim-radius-mm", type=float, help="rimmed: inner rim radius (masked)")
    c.add_argument("--points", help="rimmed: CSV rows u_px,v_px,x_mm,y_mm (no header)")
    c.add_argument("--checkerboard", help="rimmed: folder of checkerboard images for the intrinsics")
    c.add_argument("--board", default="9x6x10",
                   help="rimmed: checkerboard inner corners and square, COLSxROWSxMM (default 9x6x10)")
    c.add_argument("--forward", choices=("right", "left"), default="right",
                   help="rimmed: direction of travel in the image (the entry side)")
    c.add_argument("--focal-px", type=float, help="tof: focal length in pixels")
    c.add_argument("--roi", help="tof: soil region X,Y,W,H in pixels (default: the top half, inset)")
    c.add_argument("images", nargs="*", help="wheel-legs: zero-sinkage images; tof: zero-sinkage depth images")
    m = sub.add_parser("measure", help="sinkage of each image (one JSON object per line)")
    m.add_argument("--calib", required=True)
    g = m.add_mutually_exclusive_group()
    g.add_argument("--leg-angle", type=float, metavar="DEG", help="wheel-legs: the stance leg's angle")
    g.add_argument("--leg-angles", metavar="F.csv", help="wheel-legs: per image: DEG, or FILE,DEG[,PITCH_DEG]")
    m.add_argument("--pitch-deg", type=float, default=0.0, help="wheel-legs: body pitch for Eq. 5 (default 0)")
    m.add_argument("--debug", metavar="DIR", help="write the intermediate images here")
    m.add_argument("images", nargs="+")
    s = sub.add_parser("slip", help="ground speed and slip of consecutive ToF intensity images")
    s.add_argument("--calib", required=True, help="a ToF calibration file")
    s.add_argument("--rate-hz", type=float, required=True)
    s.add_argument("--wheel-speed-mm-s", type=float, required=True, help="rim speed r*omega from the encoder")
    s.add_argument("images", nargs="+")


def _fail(msg: str) -> int:
    print(f"wheelsink vision: {msg}", file=sys.stderr)
    return 2


def read_angle_csv(path: str, images: list[str]) -> list[tuple[float, float | None]]:
    """Per image (angle_deg, pitch_deg or None): rows 'DEG' in image order, or 'FILE,DEG[,PITCH]'."""
    try:
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and not r[0].strip().startswith("#")]
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror or e}") from None
    by_name: dict[str, tuple[float, float | None]] = {}
    ordered: list[tuple[float, float | None]] = []
    for i, r in enumerate(rows, 1):
        cells = [c.strip() for c in r]
        try:
            if len(cells) == 1:
                ordered.append((float(cells[0]), None))
            else:
                vals = (float(cells[1]), float(cells[2]) if len(cells) > 2 and cells[2] else None)
                if not all(v is None or math.isfinite(v) for v in vals):
                    raise ValueError
                by_name[Path(cells[0]).name] = vals
        except ValueError:
            raise ValueError(f"{path}:{i}: expected DEG or FILE,DEG[,PITCH_DEG], got {','.join(cells)!r}") from None
    if ordered and by_name:
        raise ValueError(f"{path}: mixes DEG rows and FILE,DEG rows")
    if ordered:
        if len(ordered) != len(images):
            raise ValueError(f"{path}: {len(ordered)} angles for {len(images)} images")
        return ordered
    out = []
    for im in images:
        if Path(im).name not in by_name:
            raise ValueError(f"{path}: no row for {Path(im).name}")
        out.append(by_name[Path(im).name])
    return out


def run(a: argparse.Namespace) -> int:
    from host.vision.threads import one_thread

    one_thread()  # as in the daemon: the same arithmetic, the speed `make bench` reports
    if a.action == "calibrate":
        return _calibrate(a)
    if a.action == "measure":
        return _measure(a)
    return _slip(a)


def _calibrate(a: argparse.Namespace) -> int:
    from host.vision import calibration as C
    from host.vision.image_checks import read_image

    if a.method in WHEELLEG:
        from host.vision import wheelleg

        if a.mm_per_px is None or not a.mm_per_px > 0:
            return _fail("calibrate --method vbds|vbss needs --mm-per-px S (> 0)")
        if not a.images:
            return _fail("give at least one zero-sinkage image")
        angles = None
        if a.leg_angles:
            try:
                angles = [d for d, _ in read_angle_csv(a.leg_angles, a.images)]
            except ValueError as e:
                return _fail(str(e))
        imgs = []
        for f in a.images:
            img, why = read_image(f)
            if img is None:
                return _fail(f"{f}: {why}")
            imgs.append((Path(f).name, img))
        try:
            cal = wheelleg.calibrate(imgs, a.method, a.mm_per_px, angles)
        except wheelleg.CalibrationFailed as e:
            return _fail(f"calibration failed: {e}")
        C.save(cal.to_json(), a.out)
        print(f"wrote {a.out}: {len(cal.poses)} poses, hub {cal.hub_px}, stripe period "
              f"{cal.stripe_period_px:.2f} px, fit rms {cal.fit_rms_px} px", file=sys.stderr)
        return 0
    if a.method in RIMMED:
        from host.vision import rimmed

        return rimmed.calibrate_command(a)
    from host.vision import tof

    return tof.calibrate_command(a)


def _measure(a: argparse.Namespace) -> int:
    from host.vision import calibration as C
    from host.vision import result as R

    try:
        doc = C.load(a.calib)
        kind = doc["kind"]
    except C.CalibrationError as e:
        for f in a.images:
            print(json.dumps({"file": f, "sinkage_mm": None, "quality": 0.0, "reason": f"{R.NO_CALIBRATION}: {e}"}))
        print(f"wheelsink vision: {e}", file=sys.stderr)
        return 2
    per_image: list[tuple[float | None, float | None]] = [(a.leg_angle, None)] * len(a.images)
    if a.leg_angles:
        try:
            per_image = read_angle_csv(a.leg_angles, a.images)
        except ValueError as e:
            return _fail(str(e))
    debug_dir = Path(a.debug) if a.debug else None
    if debug_dir:
        debug_dir.mkdir(parents=True, exist_ok=True)
    try:
        measure_one = _measurer(kind, doc, a.calib)
    except C.CalibrationError as e:
        for f in a.images:
            print(json.dumps({"file": f, "sinkage_mm": None, "quality": 0.0, "reason": f"{R.BAD_CALIBRATION}: {e}"}))
        print(f"wheelsink vision: {e}", file=sys.stderr)
        return 2
    for f, (ang, pitch) in zip(a.images, per_image, strict=True):
        pitch_deg = a.pitch_deg if pitch is None else pitch
        dbg: dict | None = {} if debug_dir else None
        try:
            res = measure_one(f, ang, math.radians(pitch_deg), dbg)
        except Exception as e:  # a defect must not lose the other images' lines
            res = R.VisionResult.refuse(doc.get("method", "?"), R.INTERNAL, f"{type(e).__name__}: {e}")
        print(json.dumps({"file": f, **res.to_json()}), flush=True)
        if debug_dir and dbg:
            import cv2

            for stage, img in dbg.items():
                cv2.imwrite(str(debug_dir / f"{Path(f).stem}_{stage}.png"), img)
    return 0


def _measurer(kind: str, doc: dict, where: str):
    from host.vision.image_checks import read_image

    if kind == "wheelleg":
        from host.vision import wheelleg

        cal = wheelleg.WheelLegCalibration.from_json(doc, where)

        def one(f: str, ang: float | None, pitch: float, dbg: dict | None):
            img, why = read_image(f)
            if img is None:
                from host.vision.result import VisionResult

                return VisionResult.refuse(cal.method, why or "unreadable image")
            return wheelleg.measure(img, cal, ang, pitch, debug=dbg)

        return one
    if kind == "rimmed":
        from host.vision import rimmed

        return rimmed.file_measurer(doc, where)
    from host.vision import tof

    return tof.file_measurer(doc, where)


def _slip(a: argparse.Namespace) -> int:
    from host.vision import slip

    return slip.slip_command(a)


COMMAND = Command("vision", "measure sinkage / slip on camera images; make vision calibrations", add_arguments, run)
