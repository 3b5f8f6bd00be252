"""`wheelsink fusion derive-gap`: vision's measurement model g(θW) from hand-checked wheel-leg frames.

    wheelsink fusion derive-gap HANDCHECK.csv [HANDCHECK.csv...] --calib CALIB.json --out GAP.json
                                [--min-frames-per-knot 3] [--fill-sparse-knots] [--min-sinkage-mm 5]

A hand-check CSV names frames of the rover's own wheel-leg camera and, for each, what was measured by hand
(host/fusion/README.md, "Deriving the vision gap"). A header row, then one row per frame:

    image,theta_w_deg,pitch_deg,sinkage_mm
    bin/frame_0001.png,-14.2,0.6,41.5

- `image`: the frame, a path relative to the CSV's folder (or absolute);
- `theta_w_deg`: the stance leg's angle from the vertical (gravity) at the capture, as the MCU's STATE gives it
  (shaft encoder minus body pitch), degrees;
- `pitch_deg` (optional column, default 0): the body pitch at the capture (Eq. 5 uses it, as on line);
- `sinkage_mm`: the stance foot's true depth below the undisturbed surface, measured by hand (a depth gauge
  beside the foot, or the footprint's depth after the wheel has moved on); not read off the image.
Lines starting with `#` are comments.

Each image is measured exactly as the daemon measures a frame (host/vision/wheelleg.measure with the body
pitch, no leg angle), refusals and results under the fusion's quality threshold are counted and listed, and
ζ_V = ζ·(1 + g(θW)) is fitted by `fit_vision_gap` (the one fit, also used by the simulator's
hil_sim/tools/derive_vision_gap.py). A row that cannot be used is reported as FILE:LINE: reason and left out.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from host.cli import number
from host.fusion.vision_gap import DEFAULT_KNOTS_DEG, VisionGapModel, fit_vision_gap, knot_support

HANDCHECK_COLUMNS = ("image", "theta_w_deg", "pitch_deg", "sinkage_mm")
REQUIRED_COLUMNS = ("image", "theta_w_deg", "sinkage_mm")
MIN_QUALITY = 0.5  # the fusion's own threshold (SinkageFusion.min_vision_quality): lower results get no weight
MAX_SINKAGE_MM = 300.0  # longer than the leg: a typo or another unit


class GapProcedureError(ValueError):
    """The procedure cannot give a table (the message says why and what to do)."""


@dataclass(frozen=True)
class HandCheckRow:
    where: str  # FILE:LINE
    image: Path
    theta_w_deg: float
    pitch_deg: float
    sinkage_mm: float


@dataclass
class GapReport:
    rows: int = 0
    bad_rows: list[str] = field(default_factory=list)  # "FILE:LINE: reason"
    refused: list[str] = field(default_factory=list)  # "FILE:LINE IMAGE: reason" (vision gave no measurement)
    low_quality: list[str] = field(default_factory=list)
    shallow: int = 0  # true sinkage under min_sinkage_mm: no information on a relative gap
    used: int = 0
    support: list[float] = field(default_factory=list)  # per knot
    filled_knots_deg: list[float] = field(default_factory=list)
    rms_before_mm: float | None = None  # vision − truth
    rms_after_mm: float | None = None  # vision − truth·(1 + g)

    def provenance(self, inputs: Sequence[str], calib: str, methods: Sequence[str]) -> dict[str, Any]:
        return {"tool": "wheelsink fusion derive-gap",
                "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "inputs": list(inputs), "calibration": calib, "methods": list(methods), "rows": self.rows,
                "frames_used": self.used, "bad_rows": len(self.bad_rows), "refused": len(self.refused),
                "low_quality": len(self.low_quality), "shallow": self.shallow,
                "frames_per_knot": [round(s, 2) for s in self.support], "ridge_filled_knots_deg": self.filled_knots_deg,
                "vision_minus_truth_rms_mm": self.rms_before_mm, "residual_rms_mm": self.rms_after_mm}


def _number(cell: str | None, name: str, lo: float, hi: float) -> float:
    if cell is None or not cell.strip():
        raise ValueError(f"{name} is empty")
    try:
        x = float(cell)
    except ValueError:
        raise ValueError(f"{name} {cell.strip()!r} is not a number") from None
    if not (math.isfinite(x) and lo <= x <= hi):
        raise ValueError(f"{name} {cell.strip()} is outside [{lo:g}, {hi:g}]")
    return x


def read_handcheck(path: str | Path, report: GapReport) -> list[HandCheckRow]:
    """The usable rows of one hand-check CSV; each other row goes to report.bad_rows as FILE:LINE: reason."""
    p = Path(path)
    try:
        with open(p, newline="", encoding="utf-8-sig") as f:  # a spreadsheet's byte-order mark is not a column name
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise GapProcedureError(f"cannot read {p}: {getattr(e, 'strerror', None) or e}") from None
    lines = [(i, ln) for i, ln in enumerate(text.splitlines(), 1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise GapProcedureError(f"{p}: no header row (expected {','.join(HANDCHECK_COLUMNS)})")
    reader = csv.reader([ln for _, ln in lines])
    header = [c.strip() for c in next(reader)]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise GapProcedureError(f"{p}:{lines[0][0]}: header lacks {', '.join(missing)} "
                                f"(expected {','.join(HANDCHECK_COLUMNS)}; pitch_deg optional)")
    col = {c: header.index(c) for c in HANDCHECK_COLUMNS if c in header}
    out = []
    for (lineno, _), cells in zip(lines[1:], reader, strict=True):
        where = f"{p}:{lineno}"
        report.rows += 1
        try:
            if len(cells) != len(header):
                raise ValueError(f"{len(cells)} cells, the header has {len(header)}")
            image = cells[col["image"]].strip()
            if not image:
                raise ValueError("image is empty")
            img = Path(image) if Path(image).is_absolute() else p.parent / image
            if not img.is_file():
                raise ValueError(f"image {image} not found")
            pitch = _number(cells[col["pitch_deg"]], "pitch_deg", -60.0, 60.0) if "pitch_deg" in col else 0.0
            row = HandCheckRow(where, img, _number(cells[col["theta_w_deg"]], "theta_w_deg", -90.0, 90.0), pitch,
                               _number(cells[col["sinkage_mm"]], "sinkage_mm", 0.0, MAX_SINKAGE_MM))
        except ValueError as e:
            report.bad_rows.append(f"{where}: {e}")
            continue
        out.append(row)
    return out


def measure_rows(rows: Sequence[HandCheckRow], calib: dict, report: GapReport
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(θW rad, true sinkage, vision sinkage) of the rows vision measured with quality ≥ MIN_QUALITY."""
    from host.vision import wheelleg
    from host.vision.image_checks import read_image

    cal = wheelleg.WheelLegCalibration.from_json(calib, "calibration")
    th, z, zv = [], [], []
    for r in rows:
        img, why = read_image(str(r.image))
        try:
            res = wheelleg.measure(img, cal, pitch_rad=math.radians(r.pitch_deg)) if img is not None else None
        except Exception as e:  # a defect in one image's measurement must not lose the others
            res, why = None, f"internal error: {type(e).__name__}: {e}"
        if res is None or res.sinkage_mm is None:
            reason = why if res is None else (res.reason or "no measurement")
            report.refused.append(f"{r.where} {r.image.name}: {reason}")
            continue
        if res.quality < MIN_QUALITY:
            report.low_quality.append(f"{r.where} {r.image.name}: quality {res.quality:.2f}")
            continue
        th.append(math.radians(r.theta_w_deg))
        z.append(r.sinkage_mm)
        zv.append(float(res.sinkage_mm))
    return np.array(th), np.array(z), np.array(zv)


def fit_with_report(theta_w_rad: np.ndarray, true_mm: np.ndarray, vision_mm: np.ndarray, report: GapReport,
                    methods: tuple[str, ...] = ("vbds",), min_sinkage_mm: float = 5.0,
                    min_frames_per_knot: float = 3.0, fill_sparse: bool = False,
                    knots_deg: Sequence[float] = DEFAULT_KNOTS_DEG) -> VisionGapModel:
    """`fit_vision_gap` with the checks a person needs: enough frames, each knot supported (or, with
    `fill_sparse`, filled by the fit's smoothness ridge and reported), the residual before and after."""
    th, z, zv = (np.asarray(a, dtype=float) for a in (theta_w_rad, true_mm, vision_mm))
    deep = z >= min_sinkage_mm
    report.shallow = int((~deep).sum())
    th, z, zv = th[deep], z[deep], zv[deep]
    report.used = int(th.size)
    knots = np.radians(np.asarray(knots_deg, dtype=float))
    report.support = [float(s) for s in knot_support(th, knots)]
    sparse = [float(d) for d, s in zip(knots_deg, report.support, strict=True) if s < min_frames_per_knot]
    if th.size < 3 * len(knots):
        raise GapProcedureError(f"{th.size} usable frames (sinkage ≥ {min_sinkage_mm:g} mm, measured, quality ≥ "
                                f"{MIN_QUALITY}); need ≥ {3 * len(knots)}: hand-check more frames across the stance")
    if sparse and not fill_sparse:
        cnt = ", ".join(f"{d:+.0f}° ({s:.1f})" for d, s in zip(knots_deg, report.support, strict=True)
                        if s < min_frames_per_knot)
        raise GapProcedureError(f"too few frames at knot(s) {cnt}; need ≥ {min_frames_per_knot:g} each: hand-check "
                                "frames at those leg angles, or pass --fill-sparse-knots to let the fit's smoothness "
                                "fill them (reported in GAP.json)")
    report.filled_knots_deg = sparse
    model = fit_vision_gap(th, z, zv, knots, min_sinkage_mm=min_sinkage_mm, methods=methods)
    report.rms_before_mm = round(float(np.sqrt(np.mean((zv - z) ** 2))), 4)
    report.rms_after_mm = round(model.residual_sd_mm, 4)
    return model


def derive_gap(csv_paths: Sequence[str | Path], calib_path: str | Path, *, min_sinkage_mm: float = 5.0,
               min_frames_per_knot: float = 3.0, fill_sparse: bool = False, report: GapReport | None = None
               ) -> tuple[VisionGapModel, GapReport]:
    """The whole procedure: read the hand-check CSVs, measure every image, fit; the model carries its provenance.
    Raises GapProcedureError (or host.vision.calibration.CalibrationError) with a one-line reason; `report`
    (filled as it goes) then still lists the bad rows and refusals met."""
    from host.vision import calibration as C

    doc = C.load(calib_path)
    if doc["kind"] != "wheelleg":
        raise GapProcedureError(f"{calib_path}: a {doc['kind']} calibration; the vision gap is the wheel-leg "
                                "camera's (vbds / vbss)")
    report = report if report is not None else GapReport()
    rows = [r for p in csv_paths for r in read_handcheck(p, report)]
    th, z, zv = measure_rows(rows, doc, report)
    methods = (str(doc["method"]),)
    model = fit_with_report(th, z, zv, report, methods, min_sinkage_mm, min_frames_per_knot, fill_sparse)
    prov = report.provenance([str(p) for p in csv_paths], str(calib_path), methods)
    return VisionGapModel(model.theta_knots_rad, model.rel_gap, model.residual_sd_mm, methods, prov), report


def summary_lines(model: VisionGapModel, report: GapReport) -> list[str]:
    out = [f"frames used {report.used} of {report.rows} rows (bad rows {len(report.bad_rows)}, vision refused "
           f"{len(report.refused)}, quality < {MIN_QUALITY} {len(report.low_quality)}, shallower than the minimum "
           f"{report.shallow})",
           f"vision − hand-checked sinkage: rms {report.rms_before_mm} mm before, {report.rms_after_mm} mm after "
           "ζ·(1 + g(θW))",
           "knot_deg   g        frames"]
    for k, g, s in zip(model.theta_knots_rad, model.rel_gap, report.support, strict=True):
        filled = "  (ridge-filled)" if round(math.degrees(k), 6) in report.filled_knots_deg else ""
        out.append(f"{math.degrees(k):+7.1f}  {g:+.4f}  {s:7.1f}{filled}")
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("handcheck", nargs="+", metavar="HANDCHECK.csv",
                   help="hand-checked frames: image,theta_w_deg[,pitch_deg],sinkage_mm (host/fusion/README.md)")
    p.add_argument("--calib", required=True, metavar="CALIB.json",
                   help="the camera's wheel-leg calibration (`wheelsink vision calibrate --method vbds`)")
    p.add_argument("--out", required=True, metavar="GAP.json", help="the table to write (for --vision-gap)")
    p.add_argument("--min-frames-per-knot", type=number(float, 0.0, 1e6), default=3.0,
                   help="frames (hat-function weight) each 6° knot needs (default 3)")
    p.add_argument("--fill-sparse-knots", action="store_true",
                   help="let the fit's smoothness fill knots with fewer frames (listed in the output and GAP.json)")
    p.add_argument("--min-sinkage-mm", type=number(float, 0.0, MAX_SINKAGE_MM), default=5.0,
                   help="frames shallower than this carry no information on a relative gap (default 5)")


def _list_dropped(report: GapReport) -> None:
    for kind, lines in (("bad row", report.bad_rows), ("refused", report.refused), ("low quality", report.low_quality)):
        for line in lines:
            print(f"{kind}: {line}", file=sys.stderr)


def run(a: argparse.Namespace) -> int:
    from host.vision.calibration import CalibrationError

    err = sys.stderr
    report = GapReport()
    try:
        model, _ = derive_gap(a.handcheck, a.calib, min_sinkage_mm=a.min_sinkage_mm,
                              min_frames_per_knot=a.min_frames_per_knot, fill_sparse=a.fill_sparse_knots,
                              report=report)
    except (GapProcedureError, CalibrationError) as e:
        _list_dropped(report)
        print(f"wheelsink fusion derive-gap: {e}", file=err)
        return 2
    _list_dropped(report)
    try:
        model.save(a.out)
    except OSError as e:
        print(f"wheelsink fusion derive-gap: cannot write {a.out}: {e.strerror or e}", file=err)
        return 2
    for line in summary_lines(model, report):
        print(line)
    print(f"wrote {a.out}")
    return 0
