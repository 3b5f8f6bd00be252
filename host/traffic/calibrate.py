"""Fit the trafficability models from test runs ([WL] §5.1–5.2).

    wheelsink calibrate-traffic RUN_DIRS... --out MODEL.json


1. Each run directory holds the wheel-leg's fused midstance sinkage per cycle (estimates.jsonl FUSED_CYCLE,
   or the MCU's STANCE_EVENT when the run had no estimation stages) and the test bed's record of which soil,
   preparation and slip each cycle was on (truth_midstance.csv, as the simulator writes it). Cycles with
   |slip| > 5 % are left out (the measured slip of a TRAFFIC record when there is one, else the test
   bed's), and so are soils outside [WL] Table 2's dense preparations (the model has no parameters for them).
2. The rigid-wheel terramechanics (host/terra) gives ηd for every soil and every wheel of the M–R grid
   (R 5–25 cm, M 10–90 kg; width and the model parameters from the runs' record or `--preset`).
3. Eq. 11 per grid wheel: ca, cb by least squares of ηd on ζ over the cycles of the fitting soils (SSC-2 and
   SSC-3, as [WL] does, so ES-1 is extrapolated and ES-3 interpolated); R² and the RMSE on every soil.
4. Eq. 12: for each grid wheel k = the least-squares slope of ηd − 1 on ζ (intercept fixed at 1); kη1, kη2
   by least squares of k·R = kη1 + kη2·M over the grid wheels inside the valid band
   R ∈ (0.055 + 0.0014 M, 0.075 + 0.0049 M).
5. MODEL.json: the configured wheel's ca, cb (fitted for it even when it is not a grid point), kη1, kη2,
   the grid and the per-soil errors.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host.terra.rigid_wheel import PRESETS, ModelParams, TrafficRover, WheelParams, tractive_efficiency
from host.terra.soils import SOIL_TYPES
from host.traffic.model import MODEL_FORMAT, in_valid_band

GRID_R_M = tuple(float(r) for r in np.round(np.linspace(0.05, 0.25, 9), 4))
GRID_M_KG = tuple(float(m) for m in np.linspace(10, 90, 9))
FIT_SOILS = ("SSC-2", "SSC-3")
MATCH_US = 500_000


class CalibrationError(ValueError):
    pass


@dataclass(frozen=True)
class Cycle:
    sinkage_mm: float
    soil: str
    slip: float | None


def _jsonl(path: Path) -> list[dict]:
    from host.record.jsonl import read_jsonl

    return read_jsonl(path)


def load_cycles(run_dir: Path, slip_limit: float = 0.05) -> tuple[list[Cycle], dict]:
    """The usable cycles of one run and what was left out (counts by reason)."""
    run_dir = Path(run_dir)
    mid_p = run_dir / "truth_midstance.csv"
    if not mid_p.exists():
        raise CalibrationError(f"{run_dir}: no truth_midstance.csv (the record of each cycle's soil)")
    with open(mid_p) as f:
        rows = list(csv.DictReader(f))
    est = _jsonl(run_dir / "estimates.jsonl")
    measured = [(m.get("node") or 1, m["midstance_time_us"], m["sinkage_mm"]) for m in est
                if m.get("msg") == "FUSED_CYCLE"]
    source = "fused"
    if not measured:
        source = "ir"
        for m in _jsonl(run_dir / "messages.jsonl"):
            if m.get("msg") == "STANCE_EVENT" and m.get("midstance_sinkage_mm") is not None:
                # midstance_time_us is the MCU's 32-bit time: unwrap it next to the record's time
                t = m["mcu_time_us"] - ((m["mcu_time_us"] % 2**32 - m["midstance_time_us"]) % 2**32)
                measured.append((m.get("node") or 1, t, m["midstance_sinkage_mm"]))
    slips = {(m.get("node") or 1, m.get("midstance_time_us")): m.get("slip") for m in est if m.get("msg") == "TRAFFIC"}
    left = {"unmatched": 0, "slip": 0, "soil": 0}
    cycles = []
    by_node: dict[int, list[dict]] = {}
    for r in rows:
        by_node.setdefault(int(r.get("node_id") or 1), []).append(r)
    for node, t_us, z in measured:
        cand = by_node.get(node, [])
        best = min(cand, key=lambda r: abs(int(r["mcu_time_us"]) - t_us), default=None)
        if best is None or abs(int(best["mcu_time_us"]) - t_us) > MATCH_US or z is None or not math.isfinite(z):
            left["unmatched"] += 1
            continue
        slip = slips.get((node, t_us))
        if slip is None:
            slip = float(best.get("slip") or 0.0)
        if abs(slip) > slip_limit:
            left["slip"] += 1
            continue
        soil = best.get("soil", "")
        if soil not in SOIL_TYPES or (best.get("preparation") or "dense") != "dense":
            left["soil"] += 1
            continue
        cycles.append(Cycle(float(z), soil, slip))
    return cycles, {"source": source, "left_out": left}


def _terra_rover(run_dirs: list[Path], preset: str | None) -> tuple[TrafficRover, str]:
    if preset is not None:
        return PRESETS[preset], f"preset {preset}"
    seen = []
    for d in run_dirs:
        p = Path(d) / "sim_summary.json"
        if p.exists():
            t = json.loads(p.read_text()).get("trafficability")
            if t:
                seen.append(json.dumps({k: t[k] for k in ("wheel", "model", "slip")}, sort_keys=True))
    if seen and len(set(seen)) == 1:
        t = json.loads(seen[0])
        w, m = t["wheel"], t["model"]
        wheel = WheelParams(w["radius_m"], w["width_m"], w["mass_kg"], w["grousers"], w["grouser_height_m"])
        return TrafficRover(wheel, ModelParams(m["shear_modulus_m"], m["c1"], m["c2"]), t["slip"]), "the runs' record"
    if len(set(seen)) > 1:
        raise CalibrationError("the runs used different terramechanics parameters: give --preset")
    return PRESETS["literature"], "preset literature"


def _eta(soil: str, mass_kg: float, radius_m: float, rover: TrafficRover) -> float:
    w = rover.wheel
    wheel = WheelParams(radius_m, w.width_m, mass_kg, w.grousers, w.grouser_height_m)
    return tractive_efficiency(SOIL_TYPES[soil].terra(), rover.slip, wheel, rover.model)[0]


def _line(z: np.ndarray, eta: np.ndarray) -> tuple[float, float, float]:
    a = np.c_[np.ones_like(z), z]
    (ca, cb), *_ = np.linalg.lstsq(a, eta, rcond=None)
    ss = float(np.sum((eta - eta.mean()) ** 2))
    r2 = 1.0 - float(np.sum((eta - a @ [ca, cb]) ** 2)) / ss if ss > 0 else float("nan")
    return float(ca), float(cb), r2


def calibrate(run_dirs: list[Path], mass_kg: float = 50.0, radius_m: float = 0.15, preset: str | None = None,
              fit_soils: tuple[str, ...] = FIT_SOILS, grid_r_m: tuple[float, ...] = GRID_R_M,
              grid_m_kg: tuple[float, ...] = GRID_M_KG, slip_limit: float = 0.05) -> dict:
    if not run_dirs:
        raise CalibrationError("no run directories")
    cycles: list[Cycle] = []
    runs = []
    for d in run_dirs:
        c, info = load_cycles(Path(d), slip_limit)
        cycles += c
        runs.append({"dir": str(d), "cycles": len(c), **info})
    fit = [c for c in cycles if c.soil in fit_soils]
    if len({c.soil for c in fit}) < 2:
        raise CalibrationError(f"need cycles on at least two of the fitting soils {', '.join(fit_soils)}; "
                               f"have {sorted({c.soil for c in cycles})}")
    rover, terra_source = _terra_rover(run_dirs, preset)
    soils = sorted({c.soil for c in cycles})
    z_all = np.array([c.sinkage_mm for c in cycles])
    z_fit = np.array([c.sinkage_mm for c in fit])

    def wheel_fit(m: float, r: float) -> dict:
        eta_soil = {s: _eta(s, m, r, rover) for s in soils}
        e_fit = np.array([eta_soil[c.soil] for c in fit])
        ca, cb, r2 = _line(z_fit, e_fit)
        k = float(np.sum(z_fit * (e_fit - 1.0)) / np.sum(z_fit ** 2))
        e_all = np.array([eta_soil[c.soil] for c in cycles])
        pred_e = np.clip(ca + cb * z_all, 0.0, 1.0)
        pred_g = np.clip(1.0 + k * z_all, 0.0, 1.0)
        per_soil = {}
        for s in soils:
            sel = np.array([c.soil == s for c in cycles])
            per_soil[s] = {"eta_terra": eta_soil[s], "cycles": int(sel.sum()),
                           "sinkage_mean_mm": float(z_all[sel].mean()),
                           "rmse_empirical": float(np.sqrt(np.mean((pred_e[sel] - e_all[sel]) ** 2))),
                           "rmse_generalized_own_k": float(np.sqrt(np.mean((pred_g[sel] - e_all[sel]) ** 2)))}
        return {"mass_kg": float(m), "radius_m": float(r), "ca": ca, "cb_per_mm": cb, "r2": r2, "k_eta_per_mm": k,
                "in_band": bool(in_valid_band(m, r)),
                "rmse_empirical": float(np.sqrt(np.mean((pred_e - e_all) ** 2))), "per_soil": per_soil,
                "_eta_all": e_all}

    grid = [wheel_fit(m, r) for m in grid_m_kg for r in grid_r_m]
    band = [g for g in grid if g["in_band"]]
    if len({g["mass_kg"] for g in band}) < 2:
        raise CalibrationError("fewer than two masses inside the valid band: widen the grid")
    xs = np.array([g["mass_kg"] for g in band])
    ys = np.array([g["k_eta_per_mm"] * g["radius_m"] for g in band])
    (k1, k2), *_ = np.linalg.lstsq(np.c_[np.ones_like(xs), xs], ys, rcond=None)

    def rmse_general(g: dict) -> float:
        k = (k1 + k2 * g["mass_kg"]) / g["radius_m"]
        return float(np.sqrt(np.mean((np.clip(1.0 + k * z_all, 0.0, 1.0) - g["_eta_all"]) ** 2)))

    for g in grid:
        g["rmse_generalized"] = rmse_general(g)
    own = wheel_fit(mass_kg, radius_m)
    own["rmse_generalized"] = rmse_general(own)

    def mean(vals: list[float]) -> float | None:
        return float(np.mean(vals)) if vals else None

    for g in [*grid, own]:
        g.pop("_eta_all")
    return {
        "format": MODEL_FORMAT,
        "wheel": {"mass_kg": mass_kg, "radius_m": radius_m, "width_m": rover.wheel.width_m},
        "empirical": {"ca": own["ca"], "cb_per_mm": own["cb_per_mm"], "r2": own["r2"],
                      "rmse": own["rmse_empirical"], "per_soil": own["per_soil"]},
        "generalized": {"k_eta_1_m_per_mm": float(k1), "k_eta_2_m_per_mm_kg": float(k2),
                        "rmse": own["rmse_generalized"], "in_band": bool(own["in_band"])},
        "fit": {"soils": list(fit_soils), "cycles": len(fit), "cycles_all": len(cycles), "slip_limit": slip_limit,
                "terramechanics": terra_source, "runs": runs},
        "table7": {  # [WL] Table 7's summary: mean RMSE over the grid, all wheels and inside the band
            "empirical_all": mean([g["rmse_empirical"] for g in grid]),
            "empirical_band": mean([g["rmse_empirical"] for g in band]),
            "generalized_all": mean([g["rmse_generalized"] for g in grid]),
            "generalized_band": mean([g["rmse_generalized"] for g in band])},
        "valid_band": "R in (0.055 + 0.0014 M, 0.075 + 0.0049 M) m",
        "grid": [{k: v for k, v in g.items() if k != "per_soil"} for g in grid],
    }
