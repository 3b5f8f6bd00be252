"""Derive the fusion's vision measurement model g(θW) (host/fusion/vision_gap.py) from a run with simulator truth.

    python -m hil_sim.tools.derive_vision_gap RUN_DIR [RUN_DIR...] [--node 1] [--out GAP.json]

Pairs every vision result (`vision.jsonl`) with the true sinkage (`truth.csv`) and the leg angle θW of the
STATE frame nearest its capture time (what the host knows on line), and fits ζ_V = ζ·(1 + g(θW)) with the host's
procedure (host/fusion/derive_gap.fit_with_report: the same fit and checks as `wheelsink fusion derive-gap` on
hand-checked frames); prints the table, its residual scatter and the form of `DEFAULT_GAP`, and writes GAP.json.
A data set's hand-check CSV (`python -m hil_sim.cameras.export --kind wheelleg`) goes through the host command
itself.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np

from host.fusion.derive_gap import GapProcedureError, GapReport, fit_with_report, summary_lines
from host.fusion.vision_gap import VisionGapModel


def pairs(run: Path, node: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(θW at capture from STATE, true sinkage, vision sinkage) for one run's node."""
    with open(run / "truth.csv") as f:
        truth = {int(r["mcu_time_us"]): float(r["sinkage_mm"]) for r in csv.DictReader(f) if int(r["node_id"]) == node}
    states = {}
    for line in (run / "messages.jsonl").read_text().splitlines():
        m = json.loads(line) if line.strip() else {}
        if m.get("msg") == "STATE" and m.get("node") == node and m.get("theta_w_rad") is not None:
            states[int(m["mcu_time_us"])] = float(m["theta_w_rad"])
    ts = np.array(sorted(set(states) & set(truth)))
    th, z, zv = [], [], []
    for line in (run / "vision.jsonl").read_text().splitlines():
        v = json.loads(line) if line.strip() else {}
        cap = v.get("capture_us", v.get("capture_time_us"))
        if v.get("node") != node or cap is None or v.get("sinkage_mm") is None or ts.size == 0:
            continue
        j = int(ts[np.argmin(np.abs(ts - int(cap)))])
        if abs(j - int(cap)) > 20_000:
            continue
        th.append(states[j])
        z.append(truth[j])
        zv.append(float(v["sinkage_mm"]))
    return np.array(th), np.array(z), np.array(zv)


def derive(runs: list[Path], node: int = 1, report: GapReport | None = None) -> VisionGapModel:
    parts = [pairs(r, node) for r in runs]
    report = report if report is not None else GapReport()
    th, z, zv = (np.concatenate([p[k] for p in parts]) for k in range(3))
    report.rows = int(th.size)
    m = fit_with_report(th, z, zv, report, fill_sparse=True)
    prov = {**report.provenance([str(r) for r in runs], "the run's own", m.methods),
            "tool": "python -m hil_sim.tools.derive_vision_gap", "node": node}
    return VisionGapModel(m.theta_knots_rad, m.rel_gap, m.residual_sd_mm, m.methods, prov)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--node", type=int, default=1)
    ap.add_argument("--out", type=Path, help="write the table here (for --vision-gap)")
    a = ap.parse_args(argv)
    report = GapReport()
    try:
        m = derive(a.runs, a.node, report)
    except (GapProcedureError, OSError) as e:
        print(f"derive_vision_gap: {e}")
        return 2
    print("\n".join(summary_lines(m, report)))
    if a.out:
        m.save(a.out)
        print(f"wrote {a.out}")
    degs = ", ".join(f"{math.degrees(k):.0f}" for k in m.theta_knots_rad)
    print(f"knots (deg): {degs}")
    print("rel_gap=(" + ", ".join(f"{g:.4f}" for g in m.rel_gap) + f"), residual_sd_mm={m.residual_sd_mm:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
