"""`wheelsink report RUN_DIR`: PNG plots of a run (matplotlib), from the daemon's logs and, when the run has
one, the simulator's truth.

- `sinkage_time.png`: sinkage vs time per wheel — IR (STATE), vision (vision.jsonl), fused (FUSED), truth.
- `stance_phase.png`: θW vs sinkage per wheel ([WL] Fig. 4 right): IR and fused, truth when known.
- `midstance_per_soil.png`: fused midstance sinkage per cycle, grouped by soil (truth_midstance.csv) or
  as one group without truth.
- `traverse_class.png`: GO / MAYBE / NO-GO per cycle along the traverse; the distance is the wheel's
  odometry, shaft angle × r_eff (r_eff = stride / α = 2·lL·sin(α/2)/α).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from host.cli import Command
from host.units import wrap_half

COLORS = {"GO": "tab:green", "MAYBE": "tab:orange", "NO-GO": "tab:red"}


class ReportError(ValueError):
    pass


def _jsonl(path: Path) -> list[dict]:
    from host.record.jsonl import read_jsonl

    return read_jsonl(path)


def _csv(p: Path) -> list[dict]:
    if not p.exists():
        return []
    with open(p) as f:
        return list(csv.DictReader(f))


def _r_eff_mm(leg_length_mm: float = 180.0, n_legs: int = 5) -> float:
    alpha = 2 * math.pi / n_legs
    return 2 * leg_length_mm * math.sin(alpha / 2) / alpha


def make_report(run_dir: Path, out_dir: Path | None = None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    msgs = _jsonl(run_dir / "messages.jsonl")
    if not msgs:
        raise ReportError(f"{run_dir}: no messages.jsonl (is this a run directory?)")
    est = _jsonl(run_dir / "estimates.jsonl")
    vision = _jsonl(run_dir / "vision.jsonl")
    truth = _csv(run_dir / "truth.csv")
    mid = _csv(run_dir / "truth_midstance.csv")
    out_dir = Path(out_dir) if out_dir else run_dir / "report"
    out_dir.mkdir(parents=True, exist_ok=True)
    nodes = sorted({m.get("node") or 0 for m in msgs if m.get("msg") == "STATE"})
    states = {n: [m for m in msgs if m.get("msg") == "STATE" and (m.get("node") or 0) == n] for n in nodes}
    fused = {n: [m for m in est if m.get("msg") == "FUSED" and (m.get("node") or 0) == n] for n in nodes}
    cycles = {n: [m for m in est if m.get("msg") == "FUSED_CYCLE" and (m.get("node") or 0) == n] for n in nodes}
    traffic = {n: [m for m in est if m.get("msg") == "TRAFFIC" and (m.get("node") or 0) == n] for n in nodes}
    tr = {n: [r for r in truth if int(r.get("node_id") or 1) == n] for n in nodes}
    written = []

    def save(fig, name: str) -> None:
        p = out_dir / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)

    # 1. sinkage vs time
    fig, axes = plt.subplots(len(nodes), 1, figsize=(12, 3.2 * len(nodes)), squeeze=False, sharex=True)
    for ax, n in zip(axes[:, 0], nodes, strict=True):
        st = states[n]
        ax.plot([s["mcu_time_us"] / 1e6 for s in st], [s.get("ir_sinkage_mm") for s in st], lw=0.6, color="0.6",
                label="IR (MCU)")
        v = [r for r in vision if (r.get("node") or 0) == n and r.get("sinkage_mm") is not None]
        if v:
            ax.plot([r.get("capture_us", r.get("capture_time_us", 0)) / 1e6 for r in v], [r["sinkage_mm"] for r in v],
                    ".", ms=3, color="tab:blue", label="vision")
        if fused[n]:
            ax.plot([f["mcu_time_us"] / 1e6 for f in fused[n]], [f["sinkage_mm"] for f in fused[n]], lw=1.0,
                    color="tab:purple", label="fused")
        if tr[n]:
            ax.plot([int(r["mcu_time_us"]) / 1e6 for r in tr[n]], [float(r["sinkage_mm"]) for r in tr[n]], lw=0.8,
                    color="k", ls="--", label="truth")
        ax.set_ylabel(f"node {n} sinkage mm")
        ax.legend(loc="upper right", fontsize=8, ncol=4)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("MCU time s")
    save(fig, "sinkage_time.png")

    # 2. stance phase: theta_W vs sinkage
    fig, axes = plt.subplots(1, len(nodes), figsize=(6 * len(nodes), 4.5), squeeze=False)
    for ax, n in zip(axes[0], nodes, strict=True):
        st = states[n]
        ax.plot([math.degrees(s["theta_w_rad"]) for s in st if s.get("theta_w_rad") is not None],
                [s.get("ir_sinkage_mm") for s in st if s.get("theta_w_rad") is not None], ".", ms=1.5, color="0.6",
                label="IR")
        fmap = {f["mcu_time_us"]: f["sinkage_mm"] for f in fused[n]}
        pts = [(math.degrees(s["theta_w_rad"]), fmap[s["mcu_time_us"]]) for s in st
               if s["mcu_time_us"] in fmap and s.get("theta_w_rad") is not None]
        if pts:
            ax.plot(*zip(*pts, strict=True), ".", ms=1.5, color="tab:purple", label="fused")
        if tr[n]:
            ax.plot([math.degrees(float(r["theta_w_rad"])) for r in tr[n]], [float(r["sinkage_mm"]) for r in tr[n]],
                    ".", ms=1, color="k", label="truth")
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel("θW deg (0 = midstance)")
        ax.set_ylabel("sinkage mm")
        ax.set_title(f"node {n}: stance phase")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    save(fig, "stance_phase.png")

    # 3. midstance sinkage per soil
    fig, ax = plt.subplots(figsize=(8, 4.5))
    groups: dict[str, list[float]] = {}
    for n in nodes:
        rows = [r for r in mid if int(r.get("node_id") or 1) == n]
        for c in cycles[n]:
            soil = "all"
            if rows:
                r = min(rows, key=lambda r: abs(int(r["mcu_time_us"]) - c["midstance_time_us"]))
                if abs(int(r["mcu_time_us"]) - c["midstance_time_us"]) < 500_000:
                    soil = r.get("soil") or "?"
            groups.setdefault(soil, []).append(c["sinkage_mm"])
    if groups:
        names = sorted(groups, key=lambda k: sum(groups[k]) / len(groups[k]))
        ax.boxplot([groups[k] for k in names], tick_labels=names)
        for i, k in enumerate(names, start=1):
            ax.plot([i] * len(groups[k]), groups[k], ".", color="tab:purple", alpha=0.5)
    ax.axhline(7, color=COLORS["GO"], ls=":", label="GO ≤ 7 mm")
    ax.axhline(75, color=COLORS["NO-GO"], ls=":", label="NO-GO ≥ 75 mm")
    ax.set_ylabel("fused midstance sinkage mm")
    ax.set_title("midstance sinkage per soil")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, "midstance_per_soil.png")

    # 4. class along the traverse (odometry)
    fig, ax = plt.subplots(figsize=(12, 1.2 + 1.0 * len(nodes)))
    r_eff = _r_eff_mm()
    for k, n in enumerate(nodes):
        st = states[n]
        if not st:
            continue
        # unwrap the shaft angle; odometry distance at each STATE time
        times, dist, prev, acc = [], [], None, 0.0
        for s in st:
            a = s.get("leg_angle_rad")
            if a is None:
                continue
            if prev is not None:
                d = wrap_half(a - prev, 2 * math.pi)
                acc += d
            prev = a
            times.append(s["mcu_time_us"])
            dist.append(acc * r_eff / 1e3)
        for t in traffic[n]:
            tm = t.get("midstance_time_us")
            if tm is None or not times:
                continue
            j = min(range(len(times)), key=lambda i: abs(times[i] - tm))
            ax.scatter(dist[j], k, color=COLORS.get(t["class"], "0.5"), s=60, marker="s")
    ax.set_yticks(range(len(nodes)), [f"node {n}" for n in nodes])
    for cls, col in COLORS.items():
        ax.scatter([], [], color=col, marker="s", label=cls)
    ax.set_xlabel("distance from odometry m")
    ax.set_title("trafficability per stance cycle along the traverse")
    ax.legend(fontsize=8, ncol=3, loc="upper left")
    ax.grid(alpha=0.3, axis="x")
    save(fig, "traverse_class.png")
    return written


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--out", metavar="DIR", help="where the PNGs go (default RUN_DIR/report)")


def run(args: argparse.Namespace) -> int:
    try:
        paths = make_report(Path(args.run_dir), Path(args.out) if args.out else None)
    except (ReportError, OSError) as e:
        print(f"wheelsink report: {e}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0


COMMAND = Command("report", "PNG plots of a run: sinkage vs time, stance phase, midstance per soil, classes",
                  add_arguments, run)
