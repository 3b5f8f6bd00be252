"""Vision's measurement model: the visible leg–soil interface is not the true sinkage.

Around a foot the soil is pushed up ahead of it (bulge) and left lower behind it (rut). The camera sees the
interface where the leg's edges cross that surface, so vision measures the true sinkage ζ plus a gap that
depends on which side of the foot faces the camera's view of the interface — the leg angle θW over the stance
cycle — and scales with the sinkage (bulge and rut are displaced soil, proportional to the depth):

    ζ_V = ζ · (1 + g(θW))

g is a piecewise-linear table over θW. `fit_vision_gap` derives it from frames with known truth (a calibration
run: simulator truth, or manual measurements of the real rover's images, as [WL] §4.1 does); its residual
scatter is vision's per-frame noise once the gap is modelled. The default table (`DEFAULT_GAP`) and how it
was derived are in host/fusion/README.md ("Vision measurement model").

A table is kept in a versioned JSON file (`VisionGapModel.save` / `load`, validated on load), written by
`wheelsink fusion derive-gap` (host/fusion/derive_gap.py) and read by `wheelsink daemon | run --vision-gap`:

    {"format": "wheelsink-vision-gap/1", "methods": ["vbds"], "knots_deg": [-36, ..., 36],
     "rel_gap": [...], "residual_sd_mm": 0.45, "provenance": {...how it was derived...}}
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

GAP_FORMAT = "wheelsink-vision-gap/1"
DEFAULT_KNOTS_DEG = tuple(range(-36, 37, 6))  # a stance spans ±α/2 = ±36°


class GapFileError(ValueError):
    """A vision-gap file cannot be used (the message says why, in one line)."""


@dataclass(frozen=True)
class VisionGapModel:
    theta_knots_rad: tuple[float, ...]
    rel_gap: tuple[float, ...]  # g at each knot: (ζ_V − ζ) / ζ
    residual_sd_mm: float  # vision's scatter about ζ·(1 + g(θW)) on the frames the table was derived from
    methods: tuple[str, ...] = ("vbds",)  # the vision methods (result `method`) it was derived for
    # how it was derived (frames, refusals, residual, inputs); kept in the file, not part of the model's value
    provenance: dict[str, Any] | None = field(default=None, compare=False, hash=False)

    def applies_to(self, method: str | None) -> bool:
        return method is not None and method in self.methods

    def __post_init__(self) -> None:
        k, g = self.theta_knots_rad, self.rel_gap
        if len(k) < 2 or len(k) != len(g):
            raise ValueError("VisionGapModel needs ≥ 2 knots and one gap per knot")
        finite = all(math.isfinite(v) for v in (*k, *g, self.residual_sd_mm))
        if not finite or any(b <= a for a, b in zip(k[:-1], k[1:], strict=True)):
            raise ValueError("VisionGapModel knots must be finite and increasing, gaps finite")
        if not self.residual_sd_mm > 0 or any(abs(v) >= 0.5 for v in g):
            raise ValueError("VisionGapModel: residual sd must be > 0 and every |gap| < 0.5")

    def to_json(self) -> dict[str, Any]:
        return {"format": GAP_FORMAT, "methods": list(self.methods),
                "knots_deg": [round(math.degrees(k), 6) for k in self.theta_knots_rad],
                "rel_gap": [round(g, 6) for g in self.rel_gap], "residual_sd_mm": round(self.residual_sd_mm, 6),
                "provenance": self.provenance or {}}

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def from_json(cls, doc: Any, where: str = "vision gap") -> VisionGapModel:
        """Raises GapFileError with a one-line reason for anything but a well-formed table."""
        if not isinstance(doc, dict):
            raise GapFileError(f"{where}: not a JSON object")
        if doc.get("format") != GAP_FORMAT:
            raise GapFileError(f"{where}: format {doc.get('format')!r}, expected {GAP_FORMAT!r}")
        unknown = set(doc) - {"format", "methods", "knots_deg", "rel_gap", "residual_sd_mm", "provenance"}
        if unknown:
            raise GapFileError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}")

        def numbers(key: str) -> list[float]:
            v = doc.get(key)
            if not isinstance(v, list) or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
                raise GapFileError(f"{where}: {key} must be a list of numbers")
            return [float(x) for x in v]

        knots, gaps = numbers("knots_deg"), numbers("rel_gap")
        if any(abs(k) > 90 for k in knots):
            raise GapFileError(f"{where}: knots_deg must lie within ±90°")
        sd = doc.get("residual_sd_mm")
        if not isinstance(sd, int | float) or isinstance(sd, bool):
            raise GapFileError(f"{where}: residual_sd_mm must be a number")
        methods = doc.get("methods")
        if not (isinstance(methods, list) and methods and all(isinstance(m, str) and m for m in methods)):
            raise GapFileError(f"{where}: methods must be a non-empty list of vision method names")
        prov = doc.get("provenance", {})
        if not isinstance(prov, dict):
            raise GapFileError(f"{where}: provenance must be an object")
        try:
            return cls(tuple(math.radians(k) for k in knots), tuple(gaps), float(sd), tuple(methods), prov)
        except ValueError as e:
            raise GapFileError(f"{where}: {e}") from None

    @classmethod
    def load(cls, path: str | Path) -> VisionGapModel:
        from host.json_file import read_json_file

        return cls.from_json(read_json_file(path, "vision gap", GapFileError), str(path))

    def gain(self, theta_w_rad: float | None) -> float:
        """dζ_V/dζ at this leg angle (1 + g); beyond the table the end values hold; unknown θW: the mean gap."""
        if theta_w_rad is None or not math.isfinite(theta_w_rad):
            return 1.0 + float(np.mean(self.rel_gap))
        return 1.0 + float(np.interp(theta_w_rad, self.theta_knots_rad, self.rel_gap))


def fit_vision_gap(theta_w_rad: Sequence[float], true_mm: Sequence[float], vision_mm: Sequence[float],
                   knots_rad: Sequence[float] | None = None, min_sinkage_mm: float = 5.0,
                   methods: tuple[str, ...] = ("vbds",)) -> VisionGapModel:
    """Least-squares piecewise-linear g(θW) (hat-function basis on the knots) from frames with known truth.

    Frames with a true sinkage under `min_sinkage_mm` carry no information on a relative gap and are left out.
    """
    th, z, zv = (np.asarray(a, dtype=float) for a in (theta_w_rad, true_mm, vision_mm))
    ok = np.isfinite(th) & np.isfinite(z) & np.isfinite(zv) & (z >= min_sinkage_mm)
    th, z, zv = th[ok], z[ok], zv[ok]
    knots = np.asarray(knots_rad if knots_rad is not None else np.radians(DEFAULT_KNOTS_DEG))
    if th.size < 3 * len(knots):
        raise ValueError(f"fit_vision_gap: {th.size} usable frames, need ≥ {3 * len(knots)}")
    # ζ_V − ζ = ζ · Σ_k g_k φ_k(θW), φ_k the hat functions of linear interpolation on the knots
    basis = np.stack([np.interp(th, knots, np.eye(len(knots))[k]) for k in range(len(knots))], axis=1)
    a = basis * z[:, None]
    # a small pull towards the neighbours' mean keeps knots with few frames defined (second-difference ridge)
    d2 = np.diff(np.eye(len(knots)), 2, axis=0) * float(np.sqrt(th.size) * np.mean(z) * 0.05)
    g, *_ = np.linalg.lstsq(np.vstack([a, d2]), np.concatenate([zv - z, np.zeros(len(d2))]), rcond=None)
    resid = zv - z * (1.0 + basis @ g)
    return VisionGapModel(tuple(float(k) for k in knots), tuple(float(v) for v in g),
                          float(np.sqrt(np.mean(resid ** 2))), methods)


def knot_support(theta_w_rad: Sequence[float], knots_rad: Sequence[float]) -> np.ndarray:
    """Per knot, the frames' summed hat-function weight: how many frames the knot's value rests on."""
    th = np.asarray(theta_w_rad, dtype=float)
    th = th[np.isfinite(th)]
    k = np.asarray(knots_rad, dtype=float)
    return np.array([np.interp(th, k, np.eye(len(k))[i]).sum() for i in range(len(k))])


# Derived by `python -m hil_sim.tools.derive_vision_gap` on flat-dense-ssc3, wheelleg:normal (see README).
DEFAULT_GAP = VisionGapModel(theta_knots_rad=tuple(math.radians(d) for d in range(-36, 37, 6)),
                             rel_gap=(-0.0898, -0.0790, -0.0774, -0.0689, -0.0587, -0.0426, -0.0338, -0.0190,
                                      -0.0002, 0.0117, 0.0215, 0.0366, 0.0227),
                             residual_sd_mm=0.453)
