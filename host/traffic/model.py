"""Tractive efficiency from midstance sinkage: [WL] Eq. 11 (empirical, per wheel M, R) and Eq. 12 (generalized).

    Eq. 11   ηd = ca + cb·ζ                       (ζ: wheel-leg midstance sinkage, mm)
    Eq. 12   ηd = 1 + kη·ζ,  kη = (kη1 + kη2·M) / R,   valid for R ∈ (0.055 + 0.0014·M, 0.075 + 0.0049·M) m

Predictions are clipped to [0, 1] (a negative efficiency is an immobile or negative-drawbar-pull wheel:
ηd = 0, as the terramechanics truth saturates it). A model file (`wheelsink calibrate-traffic --out`) replaces
the paper's coefficients; it is validated on load (`ModelError` with a one-line reason).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

MODEL_FORMAT = "wheelsink-traffic-model/1"
# [WL] Table 6: (M kg, R m) -> (ca, cb per mm, R²)
TABLE6: dict[tuple[float, float], tuple[float, float, float]] = {
    (50.0, 0.08): (1.184, -0.030, 0.77),
    (50.0, 0.15): (1.025, -0.017, 0.95),
    (50.0, 0.22): (0.972, -0.012, 0.97),
    (22.0, 0.15): (0.966, -0.011, 0.97),
    (78.0, 0.15): (1.074, -0.021, 0.70),
}
# [WL] Table 7: RMSE of the predicted ηd on the full rover, all M-R pairs and inside the valid band.
TABLE7_RMSE = {"empirical_all": 0.0629, "empirical_band": 0.0546, "generalized_all": 0.1062,
               "generalized_band": 0.0759}
# [WL] Table 8, mean ηd (%) of the primary-rover wheel (50 kg, R 15 cm, b 10 cm) from the empirical model.
TABLE8_EMPIRICAL_ETA_PCT = {"SSC-2": 58.94, "SSC-3": 15.15, "ES-1": 0.03, "ES-3": 51.05}


def fit_k_eta(rows: list[tuple[float, float, float]]) -> tuple[float, float]:
    """kη1, kη2 of Eq. 12 by least squares of cb·R = kη1 + kη2·M over (M kg, R m, cb per mm) rows."""
    n = len(rows)
    if n < 2:
        raise ValueError("need at least two (M, R, cb) rows to fit k_eta")
    xs = [m for m, _, _ in rows]
    ys = [cb * r for _, r, cb in rows]
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    if sxx == 0:
        raise ValueError("k_eta needs rows with different masses")
    k2 = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx
    return my - k2 * mx, k2


# Eq. 12 from Table 6 alone ([WL] §5.2: roughly kη1 ≈ -1.1e-3 m/mm, kη2 ≈ -2.7e-5 m/(mm·kg)): used when
# no fitted model is given and the wheel has no Table 6 row.
K_ETA_1_TABLE6_M_PER_MM, K_ETA_2_TABLE6_M_PER_MM_KG = fit_k_eta([(m, r, row[1]) for (m, r), row in TABLE6.items()])


class ModelError(ValueError):
    pass


def in_valid_band(mass_kg: float, radius_m: float) -> bool:
    """Eq. 12's range of accurate generalization."""
    return 0.055 + 0.0014 * mass_kg < radius_m < 0.075 + 0.0049 * mass_kg


def table6_row(mass_kg: float, radius_m: float) -> tuple[float, float, float] | None:
    for (m, r), row in TABLE6.items():
        if math.isclose(m, mass_kg, abs_tol=1e-6) and math.isclose(r, radius_m, abs_tol=1e-6):
            return row
    return None


@dataclass(frozen=True)
class EtaModel:
    """One wheel's ηd(ζ): empirical (ca, cb) when known, else generalized (kη1, kη2)."""

    mass_kg: float
    radius_m: float
    kind: str  # "empirical" | "generalized"
    ca: float | None = None
    cb_per_mm: float | None = None
    k_eta_1_m_per_mm: float = K_ETA_1_TABLE6_M_PER_MM
    k_eta_2_m_per_mm_kg: float = K_ETA_2_TABLE6_M_PER_MM_KG
    source: str = "[WL] Table 6"
    rmse: float | None = None  # the model's own prediction error (ηd rms); None: [WL] Table 7's for its kind

    @property
    def model_sd(self) -> float:
        if self.rmse is not None:
            return self.rmse
        band = self.valid_band
        if self.kind == "empirical":
            return TABLE7_RMSE["empirical_band" if band else "empirical_all"]
        return TABLE7_RMSE["generalized_band" if band else "generalized_all"]

    def slope_per_mm(self, kind: str | None = None) -> float:
        return self.cb_per_mm if (kind or self.kind) == "empirical" else self.k_eta_per_mm

    def predict_sd(self, sinkage_mm: float, sinkage_var_mm2: float = 0.0) -> tuple[float, float]:
        """(ηd, its standard deviation): the model's own error and the sinkage's, combined."""
        eta = self.predict(sinkage_mm)
        slope = self.slope_per_mm() or 0.0
        return eta, math.sqrt(self.model_sd ** 2 + slope ** 2 * max(sinkage_var_mm2, 0.0))

    @property
    def k_eta_per_mm(self) -> float:
        return (self.k_eta_1_m_per_mm + self.k_eta_2_m_per_mm_kg * self.mass_kg) / self.radius_m

    @property
    def valid_band(self) -> bool:
        return in_valid_band(self.mass_kg, self.radius_m)

    def predict(self, sinkage_mm: float, kind: str | None = None) -> float:
        k = kind or self.kind
        if k == "empirical":
            if self.ca is None or self.cb_per_mm is None:
                raise ModelError(f"no empirical coefficients for M {self.mass_kg:g} kg, R {self.radius_m:g} m")
            eta = self.ca + self.cb_per_mm * sinkage_mm
        else:
            eta = 1.0 + self.k_eta_per_mm * sinkage_mm
        return min(1.0, max(0.0, eta))

    @classmethod
    def for_wheel(cls, mass_kg: float, radius_m: float, kind: str = "empirical") -> EtaModel:
        """The paper's model for a wheel: its Table 6 row, or Eq. 12 with the Table 6 kη when it has none."""
        row = table6_row(mass_kg, radius_m)
        if kind == "empirical" and row is not None:
            return cls(mass_kg, radius_m, "empirical", row[0], row[1])
        return cls(mass_kg, radius_m, "generalized", row[0] if row else None, row[1] if row else None,
                   source="[WL] Eq. 12 with kη from Table 6")

    @classmethod
    def load(cls, path: Path, mass_kg: float | None = None, radius_m: float | None = None,
             kind: str = "empirical") -> EtaModel:
        """A calibrate-traffic MODEL.json; its wheel must match the configured one when one is given."""
        from host.json_file import read_json_file

        path = Path(path)
        d = read_json_file(path, "traffic model", ModelError)
        if not isinstance(d, dict) or d.get("format") != MODEL_FORMAT:
            raise ModelError(f"{path}: not a traffic model (\"format\" must be \"{MODEL_FORMAT}\")")

        def num(obj: object, key: str, where: str) -> float:
            v = obj.get(key) if isinstance(obj, dict) else None
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ModelError(f"{path}: {where}.{key} must be a finite number, got {v!r}")
            return float(v)

        wheel, emp, gen = d.get("wheel"), d.get("empirical"), d.get("generalized")
        m, r = num(wheel, "mass_kg", "wheel"), num(wheel, "radius_m", "wheel")
        if not (m > 0 and r > 0):
            raise ModelError(f"{path}: wheel.mass_kg and wheel.radius_m must be > 0")
        if mass_kg is not None and radius_m is not None and not (
                math.isclose(m, mass_kg, rel_tol=1e-6) and math.isclose(r, radius_m, rel_tol=1e-6)):
            raise ModelError(f"{path}: fitted for M {m:g} kg, R {r:g} m but the configured wheel is "
                             f"M {mass_kg:g} kg, R {radius_m:g} m")
        ca, cb = num(emp, "ca", "empirical"), num(emp, "cb_per_mm", "empirical")
        k1, k2 = num(gen, "k_eta_1_m_per_mm", "generalized"), num(gen, "k_eta_2_m_per_mm_kg", "generalized")
        if kind not in ("empirical", "generalized"):
            raise ModelError(f"model kind must be empirical or generalized, not {kind!r}")
        part = emp if kind == "empirical" else gen
        rmse = num(part, "rmse", kind) if "rmse" in part else None
        if rmse is not None and rmse < 0:
            raise ModelError(f"{path}: {kind}.rmse must be >= 0")
        return cls(m, r, kind, ca, cb, k1, k2, source=str(path), rmse=rmse)
