"""Bench rows of host/vision on the simulator's rendered truth (and exported data sets), one thread.

    vision_rows(quick) -> [row, ...]   (rows as in hil_sim/tools/bench.py: name, value, unit, baseline,
                                        baseline_value, ratio, higher_is_better)

- vbds.sinkage_mae_mm.<condition>.<flat|up7|down7>: VBDS against Eq. 5 on the truth's visible interface
  rows (`eq5_sinkage_mm`), beside VBSS on the same frames (the baseline); vbds.sinkage_std_mm.* against
  the issue's 1.5 mm; vbds.visible_minus_true_mm: what the image shows less the true sinkage.
- vbds.ms_per_frame: VBDS on 800x600 frames vs a bare cv2.Canny on the same frames (ratio: the cost of
  the whole pipeline in Cannys); vbds.pi_class_frames_per_s: a profile-based estimate for a
  Raspberry-Pi-class board vs [WL] Table 5's 700 MHz ARM11 (1.31 frame/s).
- rimmed.sinkage_mae_mm.<condition>, rimmed.tia_mae_deg.<condition> ([RW]'s conditions, and past-rim: 70-90 mm,
  deeper than R - r): normalized cuts vs the better of Otsu and k-means on the same exported frames (both
  printed in the baseline column); rimmed.ms_per_frame (320x240 working size) vs the issue's 50 ms.
- tof.sinkage_mae_mm.<condition> vs 1 mm; slip.abs_err.<slip %> vs 0.015; slip.farneback_ms_per_frame
  (224x171) vs 10 ms.
"""

from __future__ import annotations

import cProfile
import dataclasses
import json
import math
import pstats
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

# Profile-based Raspberry-Pi-class estimate: time in compiled code (OpenCV, numpy, scipy) and in the
# Python interpreter scale differently. Assumed slow-down of a Raspberry Pi 4 (Cortex-A72, 1.5 GHz) vs
# one core of this x86 machine: 4x for vectorised C, 6x for interpreted Python (orders of magnitude
# from common single-thread benchmarks; an estimate, not a measurement).
PI_FACTOR_COMPILED = 4.0
PI_FACTOR_PYTHON = 6.0
WL_SBC_FPS = 1.31  # [WL] Table 5: VBDS on the 700 MHz ARM11
SPEED_REPEATS = 7  # interleaved VBDS / Canny timing repeats (the medians are reported)
# Speed frames: the first flat frames of every condition alike (the first 40 flat frames were all
# normal and dark-led at 20 frames a cell, the two cheapest conditions).
SPEED_FRAMES_PER_CONDITION = 8


def _row(name: str, value: float, unit: str, baseline: str, baseline_value: float, higher: bool) -> dict:
    """A bench row; a figure that could not be measured (no frame measured) is None, not NaN."""

    def num(v: float) -> float | None:
        return float(v) if v is not None and math.isfinite(v) else None

    v, b = num(value), num(baseline_value)
    ratio = v / b if v is not None and b else None
    return {"name": name, "value": v, "unit": unit, "baseline": baseline, "baseline_value": b, "ratio": ratio,
            "higher_is_better": higher}


def _pinned():
    from host.vision.threads import one_thread

    return one_thread()


# ------------------------------------------------------------------------------------- wheel-legs
def _wheelleg_calibration():
    from hil_sim.cameras.wheelleg import WheelLegCamera, WheelLegState
    from host.vision import wheelleg as W

    cam = WheelLegCamera("normal", 1)
    frames = [(f"zero_{k}", cam.render(WheelLegState(0.1 * k, math.radians(a), 0.0, -15.0,
                                                     ground_x_mm=50.0 * k), k).image)
              for k, a in enumerate((-30, -15, 0, 15, 30))]
    return W.calibrate(frames, "vbds", 0.5)


def wheelleg_rows(n: int) -> list[dict]:
    from hil_sim.cameras.drive import WheelLegDrive
    from hil_sim.cameras.wheelleg import CONDITIONS, WheelLegCamera
    from host.vision import wheelleg as W

    cal = _wheelleg_calibration()
    rows: list[dict] = []
    gaps: list[float] = []
    timing_frames = []
    for cond in CONDITIONS:
        cam = WheelLegCamera(cond, 3)
        for slope, tag in ((0.0, "flat"), (7.0, "up7"), (-7.0, "down7")):
            drive = WheelLegDrive(terrain_pitch_deg=slope)
            e = {"vbds": [], "vbss": []}
            missing = {"vbds": 0, "vbss": 0}
            for i in range(n):
                st = drive.state(0.37 * i + 0.05)
                st = dataclasses.replace(st, pitch_rad=st.pitch_rad + math.radians(slope))
                fr = cam.render(st, i)
                if tag == "flat" and i < SPEED_FRAMES_PER_CONDITION:
                    timing_frames.append((fr.image, fr.truth.pitch_rad))
                gaps.append(fr.truth.visible_sinkage_mm - fr.truth.sinkage_mm)
                for m in e:
                    r = W.measure(fr.image, cal, pitch_rad=fr.truth.pitch_rad, method=m)
                    if r.sinkage_mm is None:
                        missing[m] += 1
                    else:
                        e[m].append(r.sinkage_mm - fr.truth.eq5_sinkage_mm)
            ds, ss = np.array(e["vbds"]), np.array(e["vbss"])
            mae_ds = float(np.abs(ds).mean()) if ds.size else math.nan
            mae_ss = float(np.abs(ss).mean()) if ss.size else math.nan
            rows.append(_row(f"vbds.sinkage_mae_mm.{cond}.{tag} ({n - missing['vbds']}/{n} measured; target 0.5)",
                             mae_ds, "mm", f"VBSS, same frames ({n - missing['vbss']}/{n})", mae_ss, False))
            rows.append(_row(f"vbds.sinkage_std_mm.{cond}.{tag}", float(ds.std()) if ds.size else math.nan, "mm",
                             "target 1.5 mm ([WL] Table 3: 1.44-1.72)", 1.5, False))
    g = np.array(gaps)
    rows.append(_row(f"vbds.visible_minus_true_mm (mean; std {g.std():.2f})", float(g.mean()), "mm",
                     "0 (the fusion's to handle)", 0.0, False))
    rows += wheelleg_speed_rows(cal, timing_frames)
    return rows


def wheelleg_speed_rows(cal, frames: list[tuple[np.ndarray, float]]) -> list[dict]:
    from host.vision import wheelleg as W

    with _pinned():
        grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f, _ in frames]
        for f, p in frames[:3]:
            W.measure(f, cal, pitch_rad=p)

        def t_canny() -> float:
            t0 = time.perf_counter()
            for g in grays:
                cv2.Canny(g, cal.settings.canny_lower, cal.settings.canny_upper)
            return (time.perf_counter() - t0) / len(grays)

        def t_vbds() -> float:
            t0 = time.perf_counter()
            for f, p in frames:
                W.measure(f, cal, pitch_rad=p)
            return (time.perf_counter() - t0) / len(frames)

        # Interleaved repeats of both, medians: a load change on the shared machine hits both alike.
        canny_s, vbds_s = [], []
        for _ in range(SPEED_REPEATS):
            canny_s.append(t_canny())
            vbds_s.append(t_vbds())
        canny, vbds = float(np.median(canny_s)), float(np.median(vbds_s))
        prof = cProfile.Profile()
        prof.enable()
        for f, p in frames:
            W.measure(f, cal, pitch_rad=p)
        prof.disable()
    compiled, total = _compiled_share(prof)
    share = compiled / total if total > 0 else 0.5
    pi_ms = 1e3 * vbds * (share * PI_FACTOR_COMPILED + (1 - share) * PI_FACTOR_PYTHON)
    return [
        _row("vbds.ms_per_frame (800x600, 1 thread, flat frames of all conditions; target <= 3x Canny)",
             1e3 * vbds, "ms", "bare cv2.Canny, same frames", 1e3 * canny, False),
        _row(f"vbds.pi_class_frames_per_s (estimate: {share:.0%} of the time in compiled code x"
             f"{PI_FACTOR_COMPILED:g}, the rest x{PI_FACTOR_PYTHON:g})", 1e3 / pi_ms, "frame/s",
             "[WL] Table 5, VBDS on the 700 MHz ARM11", WL_SBC_FPS, True),
    ]


def _compiled_share(prof: cProfile.Profile) -> tuple[float, float]:
    """(time in built-in / extension functions, total) from a profile's own times."""
    st = pstats.Stats(prof)
    compiled = total = 0.0
    for (fname, _line, _func), (_cc, _nc, tt, _ct, _callers) in st.stats.items():  # type: ignore[attr-defined]
        total += tt
        if fname == "~" or fname.startswith("<built-in"):
            compiled += tt
    return compiled, total


# ----------------------------------------------------------------------------------- rimmed wheels
def rimmed_dataset_calibration(side: dict, method: str):
    """The rimmed calibration of an exported data set (its truth.json), from point pairs as a user measures
    them on a checkerboard on the wheel (x right = -X of the simulator)."""
    from host.vision import rimmed as RM

    cam = side["camera"]
    hm = np.array(cam["homography_wheel_mm_to_px"])
    mm = np.array([[x, y] for x in (-90.0, -30.0, 30.0, 90.0) for y in (-70.0, 0.0, 70.0)])
    q = np.column_stack([-mm[:, 0], mm[:, 1], np.ones(len(mm))]) @ hm.T
    return RM.calibrate(method, (cam["width_px"], cam["height_px"]), cam["wheel_radius_mm"], cam["rim_radius_mm"],
                        q[:, :2] / q[:, 2:3], mm)


def rimmed_rows(n: int, work: Path, seed: int = 2) -> list[dict]:
    from hil_sim.cameras.export import export
    from hil_sim.cameras.rimmed import CONDITIONS
    from host.vision import rimmed as RM
    from host.vision.image_checks import read_image

    rows: list[dict] = []
    times: list[float] = []
    # [RW]'s conditions, and sinkage past the rim ([RW] §V: the boundary crosses the masked inner rim,
    # R - r = 70 mm; only its parts on the tyre are used): normal light, 70-90 mm
    cases = [(c, c, None) for c in CONDITIONS] + [("past-rim", "normal", {"sinkage_mean_mm": 80.0})]
    for cond, look, drive in cases:
        d = work / f"rimmed_{cond}"
        export("rimmed", look, n, d, seed=seed, rate_hz=0.4, drive_kwargs=drive)
        side = json.loads((d / "truth.json").read_text())
        errs = {m: ([], [], 0) for m in RM.METHODS}
        for m in RM.METHODS:
            cal = rimmed_dataset_calibration(side, m)
            es, ts, miss = [], [], 0
            for fr in side["frames"]:
                img, _ = read_image(d / fr["image"])
                with _pinned():
                    t0 = time.perf_counter()
                    r = RM.measure(img, cal)
                    if m == "ncut":
                        times.append(time.perf_counter() - t0)
                t = fr["truth"]
                if r.sinkage_mm is None:
                    miss += 1
                    continue
                es.append(abs(r.sinkage_mm - t["sinkage_mm"]))
                if t["tia_entry_rad"] is not None and r.tia_entry_deg is not None:
                    ts += [abs(r.tia_entry_deg - math.degrees(t["tia_entry_rad"])),
                           abs(r.tia_exit_deg - math.degrees(t["tia_exit_rad"]))]
                elif (t["tia_entry_rad"] is None) != (r.tia_entry_deg is None):
                    ts.append(math.nan)  # an angle where there is none, or none where there is one
            errs[m] = (es, ts, miss)

        def mae(v: list[float]) -> float:
            return float(np.mean(v)) if v else math.nan

        def note(m: str, errs: dict = errs) -> str:
            es, ts, miss = errs[m]
            return f"{m} {mae(es):.2f} ({n - miss}/{n})"

        base = min((mae(errs[m][0]) for m in ("otsu", "kmeans")), key=lambda v: (math.isnan(v), v))
        es, ts, miss = errs["ncut"]
        rows.append(_row(f"rimmed.sinkage_mae_mm.{cond} (ncut {n - miss}/{n} measured; target 3)", mae(es), "mm",
                         f"best baseline: {note('otsu')}, {note('kmeans')}", base, False))
        tb = min((mae(errs[m][1]) for m in ("otsu", "kmeans")), key=lambda v: (math.isnan(v), v))
        rows.append(_row(f"rimmed.tia_mae_deg.{cond} (target 3)", mae(ts) if ts else 0.0, "deg",
                         f"best baseline (otsu {mae(errs['otsu'][1]):.2f}, kmeans {mae(errs['kmeans'][1]):.2f})",
                         tb if ts else 0.0, False))
    rows.append(_row("rimmed.ms_per_frame (ncut, 640x480 in, 320x240 working, 1 thread)",
                     1e3 * float(np.median(times)), "ms", "target 50 ms", 50.0, False))
    return rows


# -------------------------------------------------------------------------------------- ToF, slip
def tof_rows(n: int, work: Path) -> list[dict]:
    from hil_sim.cameras.export import export
    from host.vision import slip, tof
    from host.vision.image_checks import read_image

    rows: list[dict] = []
    zero = work / "tof_zero"
    export("tof", "normal", 3, zero, seed=5, drive_kwargs={"sinkage_mm": 0.0})
    zside = json.loads((zero / "truth.json").read_text())
    depths = [(f["depth"], tof.read_depth(zero / f["depth"])[0]) for f in zside["frames"]]
    cal = tof.calibrate(depths, zside["camera"]["focal_px"])
    for cond in ("normal", "sunlight"):
        errs = []
        for sink in (10.0, 30.0, 50.0):
            d = work / f"tof_{cond}_{sink:.0f}"
            export("tof", cond, max(2, n // 3), d, seed=6, drive_kwargs={"sinkage_mm": sink})
            for fr in json.loads((d / "truth.json").read_text())["frames"]:
                r = tof.measure(tof.read_depth(d / fr["depth"])[0], cal)
                errs.append(math.inf if r.sinkage_mm is None else abs(r.sinkage_mm - fr["truth"]["sinkage_mm"]))
        rows.append(_row(f"tof.sinkage_mae_mm.{cond}", float(np.mean(errs)), "mm", "target 1 mm ([TOF] < 2)",
                         1.0, False))
    times = []
    for s in (0.0, 0.4, 0.8):
        d = work / f"slip_{s:.1f}"
        export("tof", "normal", n, d, seed=7, drive_kwargs={"slip": s})
        side = json.loads((d / "truth.json").read_text())
        errs = []
        prev = None
        for fr in side["frames"]:
            img, _ = read_image(d / fr["image"], cv2.IMREAD_GRAYSCALE)
            if prev is not None:
                depth = tof.read_depth(d / fr["depth"])[0]
                with _pinned():
                    t0 = time.perf_counter()
                    r = slip.ground_speed(prev, img, depth, cal, side["rate_hz"], fr["truth"]["rim_speed_mm_s"])
                    times.append(time.perf_counter() - t0)
                errs.append(math.inf if r.slip is None else abs(r.slip - fr["truth"]["slip"]))
            prev = img
        rows.append(_row(f"slip.abs_err.{round(100 * s)}pct (consecutive pairs, 10 Hz)", float(np.mean(errs)), "",
                         "target 0.015 ([TOF]: 0.014 / 0.034 / 0.039)", 0.015, False))
    rows.append(_row("slip.ms_per_frame (224x171: Farnebäck on the soil ROI + ToF distance, 1 thread)",
                     1e3 * float(np.median(times)), "ms", "target 10 ms", 10.0, False))
    return rows


def vision_rows(quick: bool = False, only: str | None = None, rimmed_seed: int = 2) -> list[dict]:
    """All vision rows, or one group (`only`: wheelleg, rimmed, tof)."""
    with tempfile.TemporaryDirectory(prefix="wheelsink-bench-vision-") as tmp:
        work = Path(tmp)
        rows = []
        if only in (None, "wheelleg"):
            rows += wheelleg_rows(6 if quick else 20)
        if only in (None, "rimmed"):
            rows += rimmed_rows(3 if quick else 10, work, rimmed_seed)
        if only in (None, "tof"):
            rows += tof_rows(6 if quick else 15, work)
    return rows


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m hil_sim.tools.bench_vision", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames (as `make bench` --quick)")
    ap.add_argument("--only", choices=("wheelleg", "rimmed", "tof"), help="one group of rows")
    ap.add_argument("--rimmed-seed", type=int, default=2,
                    help="data-set seed of the rimmed rows (default 2, the bench's)")
    a = ap.parse_args(argv)
    rows = vision_rows(a.quick, a.only, a.rimmed_seed)
    for r in rows:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
