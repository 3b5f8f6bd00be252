"""The IMU's attitude on level ground ("level horizon" calibration, as PX4's): measured once, off the slope states.

The fusion reads the terrain's slopes from the mean body pitch and roll over a stance cycle (host/fusion/filter.py).
An IMU whose axes are not exactly the body's (mounting, the accelerometer's residual bias) reads a constant attitude
δ = (δψ, δφ) on level ground, and the slope states would read it as terrain. The same δ is in the firmware's Eq. 3,
which places the IR spot with the measured attitude: ζ_IR errs by Δx·δψ + Δy·δφ. With δ calibrated the filter takes
δ off the attitude observations and adds that term to its IR model, so the slope states read the terrain and the
sinkage is unchanged (host/fusion/README.md, "Level offset").

`wheelsink fusion level RUN_DIR --out LEVEL.json` measures δ per wheel (MCU node) from a run's logged STATE attitude
on known-level ground: the mean over whole stance cycles (the hubs' rise and fall repeats every cycle), refused when
the run is too short, the attitude flagged invalid, or the ground evidently not level (stance-cycle means that
wander, or a mean beyond `MAX_OFFSET_DEG`). `daemon` and `run` take `--level LEVEL.json`; a malformed file is refused
at start with a one-line reason.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocol.generated.messages import Fault

FORMAT = "wheelsink-level/1"
MAX_OFFSET_DEG = 3.0  # beyond: not a level offset (a board mounted that far off, a tilted bed, the wrong file)
MIN_CYCLES = 5  # stance cycles of level ground needed
SKIP_S = 2.0  # the attitude filter's convergence at the start of a run
CYCLE_S = 2.1  # one stance cycle at 10 cm/s (stride 0.21 m): host/fusion/noise.py attitude_slope_window_s
MAX_WANDER_DEG = 1.0  # stance-cycle means further than this from the run's mean: the ground was not level
_BAD_IMU = int(Fault.IMU_INVALID | Fault.IMU_SATURATED)  # STATE fault_flags: attitude not to be trusted


class LevelFileError(ValueError):
    """A LEVEL.json that cannot be used, with a one-line reason."""


@dataclass(frozen=True)
class LevelOffset:
    """Mean body attitude (STATE pitch / roll) on level ground, rad; the IMU's level error δ."""

    pitch_rad: float = 0.0
    roll_rad: float = 0.0


@dataclass(frozen=True)
class LevelCalibration:
    """δ per MCU node (a wheel without an entry: zero), and where it came from."""

    nodes: dict[int, LevelOffset]
    source: str = ""

    def offset(self, node: int | None) -> LevelOffset:
        return self.nodes.get(node, LevelOffset()) if node is not None else LevelOffset()

    @classmethod
    def load(cls, path: str | Path) -> LevelCalibration:
        from host.json_file import read_json_file

        p = Path(path)
        doc = read_json_file(p, "level calibration", LevelFileError)
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise LevelFileError(f"{p}: not a level calibration (expected \"format\": \"{FORMAT}\")")
        nodes = doc.get("nodes")
        if not isinstance(nodes, dict) or not nodes:
            raise LevelFileError(f"{p}: \"nodes\" must be a non-empty object {{node id: {{pitch_deg, roll_deg}}}}")
        out: dict[int, LevelOffset] = {}
        for key, v in nodes.items():
            if not (isinstance(key, str) and key.isdigit() and 1 <= int(key) <= 255):
                raise LevelFileError(f"{p}: node id {key!r} is not an MCU node (1-255)")
            if not isinstance(v, dict):
                raise LevelFileError(f"{p}: node {key}: expected {{pitch_deg, roll_deg}}")
            angles = []
            for name in ("pitch_deg", "roll_deg"):
                a = v.get(name)
                if isinstance(a, bool) or not isinstance(a, (int, float)) or not math.isfinite(a):
                    raise LevelFileError(f"{p}: node {key}: {name} must be a finite number, got {a!r}")
                if abs(a) > MAX_OFFSET_DEG:
                    raise LevelFileError(f"{p}: node {key}: {name} {a:+.2f} is beyond ±{MAX_OFFSET_DEG:g}° "
                                         "(not a level offset: re-measure on level ground)")
                angles.append(math.radians(a))
            out[int(key)] = LevelOffset(*angles)
        return cls(out, str(p))


def measure(messages: list[dict], skip_s: float = SKIP_S, cycle_s: float = CYCLE_S) -> dict[int, dict]:
    """Per node: the mean STATE pitch / roll over whole stance cycles after `skip_s`, with the spread of the per-cycle
    means. Raises ValueError with the reason when a node's data cannot give a level offset."""
    per: dict[int, list[tuple[int, float, float]]] = {}
    for m in messages:
        if m.get("msg") != "STATE" or m.get("mcu_time_us") is None:
            continue
        if int(m.get("fault_flags") or 0) & _BAD_IMU:
            continue
        p, r = m.get("pitch_rad"), m.get("roll_rad")
        if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in (p, r)):
            continue
        per.setdefault(int(m.get("node") or 1), []).append((int(m["mcu_time_us"]), float(p), float(r)))
    if not per:
        raise ValueError("no STATE records with a valid attitude")
    out = {}
    for node, rows in sorted(per.items()):
        rows.sort()
        t = np.array([x[0] for x in rows]) / 1e6
        t = t - t[0]
        a = np.array([[x[1], x[2]] for x in rows])
        keep = t >= skip_s
        n_cycles = int((t[-1] - skip_s) // cycle_s) if t[-1] > skip_s else 0
        if n_cycles < MIN_CYCLES:
            raise ValueError(f"node {node}: {max(0.0, t[-1] - skip_s):.1f} s of attitude after the first {skip_s:g} s: "
                             f"need {MIN_CYCLES} stance cycles ({MIN_CYCLES * cycle_s:.1f} s) of level ground")
        t_end = skip_s + n_cycles * cycle_s
        keep &= t < t_end
        k = np.minimum(((t[keep] - skip_s) // cycle_s).astype(int), n_cycles - 1)
        cyc = np.array([a[keep][k == i].mean(axis=0) for i in range(n_cycles)])
        mean = a[keep].mean(axis=0)
        wander = np.degrees(np.abs(cyc - mean).max(axis=0))
        if np.any(wander > MAX_WANDER_DEG):
            raise ValueError(f"node {node}: stance-cycle mean attitude wanders by {wander.max():.2f}° "
                             f"(> {MAX_WANDER_DEG:g}°): the ground was not level")
        deg = np.degrees(mean)
        if np.any(np.abs(deg) > MAX_OFFSET_DEG):
            raise ValueError(f"node {node}: mean attitude pitch {deg[0]:+.2f}° roll {deg[1]:+.2f}° is beyond "
                             f"±{MAX_OFFSET_DEG:g}°: not level ground (or not a level offset)")
        sd = np.degrees(cyc.std(axis=0, ddof=1))
        out[node] = {"pitch_deg": round(float(deg[0]), 4), "roll_deg": round(float(deg[1]), 4),
                     "cycles": n_cycles, "frames": int(keep.sum()),
                     "cycle_sd_deg": {"pitch": round(float(sd[0]), 4), "roll": round(float(sd[1]), 4)},
                     "stderr_deg": {"pitch": round(float(sd[0] / math.sqrt(n_cycles)), 4),
                                    "roll": round(float(sd[1] / math.sqrt(n_cycles)), 4)}}
    return out


def _read_messages(run_dir: Path) -> list[dict]:
    p = run_dir / "messages.jsonl"
    if not p.exists():
        raise ValueError(f"{run_dir}: no messages.jsonl (is this a daemon's run directory?)")
    from host.record.jsonl import read_jsonl

    return read_jsonl(p)  # a line cut by a crash costs that line only


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run (messages.jsonl) driven on known-level ground")
    p.add_argument("--out", required=True, metavar="LEVEL.json", help="where to write the level calibration")
    p.add_argument("--skip", type=float, default=SKIP_S, metavar="SECONDS",
                   help=f"attitude convergence left out at the start (default {SKIP_S:g} s)")


def run(a: argparse.Namespace) -> int:
    run_dir = Path(a.run_dir)
    try:
        nodes = measure(_read_messages(run_dir), skip_s=a.skip)
    except ValueError as e:
        print(f"wheelsink fusion level: {e}", file=sys.stderr)
        return 2
    doc = {"format": FORMAT, "source": str(run_dir),
           "what": "mean STATE attitude on level ground per MCU node (the IMU's level error), host/fusion/level.py",
           "nodes": {str(n): v for n, v in nodes.items()}}
    Path(a.out).write_text(json.dumps(doc, indent=2) + "\n")
    for n, v in nodes.items():
        print(f"node {n}: pitch {v['pitch_deg']:+.3f}° roll {v['roll_deg']:+.3f}° "
              f"(± {v['stderr_deg']['pitch']:.3f} / {v['stderr_deg']['roll']:.3f}°, {v['cycles']} stance cycles)")
    print(f"written {a.out}")
    return 0
