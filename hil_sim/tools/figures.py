"""The README's figures, made from the simulator: `python -m hil_sim.tools.figures [--out docs/figures]`.

- vbds_stages.jpg: a wheel-leg frame (shadow condition) and the VBDS stages `vision measure --debug` writes
  (Canny edges, merged, contours with the stripe-verified leg sides, the interface);
- rimmed_stages.jpg: a rimmed-wheel frame and the normalized-cuts stages (superpixels, segments, boundary);
- report_*.png: `wheelsink report` of a `soil-tour` run with a camera on every wheel (sinkage vs time,
  stance phase, midstance per soil, classes along the traverse).
Each is made the way a user makes it (the CLI and library calls), so the pictures show what the code does.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np

TILE_PX = (400, 300)  # width, height of one stage in a montage


def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = cv2.resize(img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), TILE_PX,
                     interpolation=cv2.INTER_AREA)
    cv2.rectangle(img, (0, 0), (8 + 9 * len(text), 22), (0, 0, 0), -1)
    cv2.putText(img, text, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def _montage(tiles: list[np.ndarray], cols: int) -> np.ndarray:
    blank = np.zeros_like(tiles[0])
    rows = [tiles[i:i + cols] + [blank] * (cols - len(tiles[i:i + cols])) for i in range(0, len(tiles), cols)]
    return np.vstack([np.hstack(r) for r in rows])


def vbds_figure(out: Path, work: Path) -> Path:
    from hil_sim.cameras.export import export
    from host.cli import main

    d = work / "wheelleg"
    export("wheelleg", "shadow", 1, d, seed=4, t0_s=1.3)
    img = sorted(d.glob("frame_*.png"))[0]
    dbg = work / "wheelleg_debug"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        rc = main(["vision", "measure", "--calib", str(d / "vision_calibration.json"), "--debug", str(dbg), str(img)])
    res = json.loads(printed.getvalue().splitlines()[0]) if rc == 0 else {}
    if res.get("sinkage_mm") is None:
        raise RuntimeError(f"vision measure gave no result on the figure's frame: {res}")
    shown = json.loads((d / "truth.json").read_text())["frames"][0]["truth"]["eq5_sinkage_mm"]
    title = f"frame (shadow): {res['sinkage_mm']:.1f} mm, image shows {shown:.1f}"
    stages = [(title, img)] + [(s, dbg / f"{img.stem}_{s}.png") for s in ("edges", "merged", "contours", "interface")]
    tiles = [_label(cv2.imread(str(p)), name) for name, p in stages]
    path = out / "vbds_stages.jpg"
    cv2.imwrite(str(path), _montage(tiles, 3), [cv2.IMWRITE_JPEG_QUALITY, 85])
    return path


def rimmed_figure(out: Path, work: Path) -> Path:
    from hil_sim.cameras.export import export
    from hil_sim.tools.bench_vision import rimmed_dataset_calibration
    from host.vision import rimmed as RM
    from host.vision.image_checks import read_image

    d = work / "rimmed"
    export("rimmed", "self-shadow", 1, d, seed=2, rate_hz=0.4)
    side = json.loads((d / "truth.json").read_text())
    cal = rimmed_dataset_calibration(side, "ncut")
    img, _ = read_image(d / side["frames"][0]["image"])
    dbg: dict[str, np.ndarray] = {}
    r = RM.measure(img, cal, debug=dbg)
    t = side["frames"][0]["truth"]["sinkage_mm"]
    name = f"frame (self-shadow): {r.sinkage_mm:.1f} mm, truth {t:.1f}" if r.sinkage_mm is not None else "frame"
    tiles = [_label(img, name)] + [_label(dbg[s], s) for s in ("superpixels", "segments", "boundary") if s in dbg]
    path = out / "rimmed_stages.jpg"
    cv2.imwrite(str(path), _montage(tiles, 2), [cv2.IMWRITE_JPEG_QUALITY, 85])
    return path


def report_figures(out: Path, work: Path, duration_s: float) -> list[Path]:
    from hil_sim.runner import SimOptions
    from hil_sim.tools.run import run_scenario
    from host.report import make_report

    run = work / "soil-tour"
    run_scenario("soil-tour", run, duration_s, SimOptions(seed=1), camera="wheelleg:normal", mcap=False)
    paths = []
    for p in make_report(run, work / "report"):
        dst = out / f"report_{p.name}"
        shutil.copyfile(p, dst)
        paths.append(dst)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil_sim.tools.figures", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    ap.add_argument("--duration", type=float, default=80.0, help="soil-tour run length, s (the whole tour: 80)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        written = [vbds_figure(a.out, work), rimmed_figure(a.out, work), *report_figures(a.out, work, a.duration)]
    for p in written:
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
