"""Noise parameters of the sinkage filter, each derived from the sensors and the terrain (host/fusion/README.md).

One set for every scenario and every wheel: nothing here is fitted to a run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.stats import chi2


@dataclass(frozen=True)
class FusionNoise:
    # IR sinkage (Eq. 3) white noise: GP2Y0A41SK0F output noise 10 mV rms × |dL/dV| ≈ 88 mm/V at 100 mm
    # (0.88 mm), calibration-table error 0.12 mm rms, attitude error ~0.3° × lL·sin θW ≲ 0.5 mm → 1.0 mm.
    ir_sd_mm: float = 1.0
    # Vision (VBDS) sinkage: [WL] Table 3 standard deviation against manual truth, 1.44–1.72 mm.
    vision_sd_mm: float = 1.6
    # Optionally use vision near midstance only (|θW| at the capture ≤ this; 0 = every frame, the default).
    # The simulated VBDS error swings with θW (−3 mm in the contact phase, +1 mm in the propulsive one), a
    # sawtooth the filter partly takes for a slope; gating at 12° measured better on flat-loose-ssc3 (1.8 vs
    # 2.0 mm) and worse on slope-ssc3 (2.2 vs 2.1 mm), so it is off.
    vision_max_theta_w_rad: float = 0.0
    # Vision innovation gate (filter.py, SinkageFusion._gate_vision): a result whose normalized innovation squared
    # ν²/S at its capture time (S = H·P⁻·Hᵀ + σ_V², the prior there) exceeds the chi-square (1 dof) bound of tail
    # probability `vision_gate_p` gets no weight. p = 1e-4 → ν²/S > 15.1 (3.9σ): with the model right, one good
    # result in 10⁴ is lost (one per ~33 min of 5 Hz vision per wheel, costing 0.2 s of vision), while a 45 mm
    # error at S ≈ 2·σ_V² (the filter settled) is ~300. Wide P (the start: σ_ζ 50 mm; DLS) widens S, so the gate
    # cannot lock vision out while the filter does not know the sinkage. `vision_gate_run` rejected results in a
    # row, with innovations of one sign, are a real change (a soil step the IR did not show): they are applied
    # after all, from the first of them, with ζ and b re-opened (host/fusion/README.md, "Vision innovation gate").
    vision_gate_p: float = 1e-4
    vision_gate_run: int = 3
    # Sinkage dynamics, random walk per phase. In single-leg stance the foot is planted: its depth creeps as
    # it takes the whole load, ~1–2 mm over the ~1 s of SLS → 2 mm²/s. In double-leg stance the hub rests on
    # the foot that holds it highest; the nearest-vertical leg is then lifted out of its hole by the height
    # difference of the two feet, the chord 2·lL·sin(α/2) (212 mm) times the slope (26 mm at 7°) plus their
    # sinkage difference (cycle-to-cycle spread, ~2 mm), within the ~0.2 s of DLS:
    # q = ((chord·s)² + 2²) / 0.2 mm²/s with s the filter's own slope estimate (and its variance).
    sls_sinkage_rate_var_mm2_s: float = 2.0
    dls_duration_s: float = 0.2
    dls_foot_difference_sd_mm: float = 2.0
    # IR bias (slow IR errors that are not the longitudinal slope: cross slope yw·tan φT — 8.7 mm at 5°,
    # attitude bias, table offset): first-order Gauss–Markov, stationary 5 mm. Its sources change over metres
    # of terrain or not at all: correlation time 200 s (20 m at 10 cm/s). Its process noise 2σ²/τ =
    # 0.25 mm²/s is then well below the planted foot's creep (2 mm²/s), so IR alone moves ζ, not b; with
    # vision (σ_V² / 5 Hz = 0.5 mm²·s) b still settles within ~1.5 s.
    ir_bias_sd_mm: float = 5.0
    ir_bias_tau_s: float = 200.0
    # Terrain slope tan ψT under the wheel: random walk; the simulated (and [WL] test-bed) slopes change by
    # ~0.12 (7°) over ~0.3 m = 3 s → 0.05 per √s.
    slope_rate_sd_per_sqrt_s: float = 0.05
    # Terrain slope from the attitude (mean body pitch over one stance cycle): the body pitch oscillates
    # ±1.5° with the hubs and lags a slope change by one wheelbase (0.45 m = 4.5 s): 3° rms.
    attitude_slope_sd_rad: float = math.radians(3.0)
    # Cross slope tan φT from the attitude (mean body roll over the same window): the front axle is rigid with the
    # chassis and the rear one pivots, so the body rolls with the terrain under the front hubs, without the
    # wheelbase lag of the pitch; each hub's rise and fall repeats every stance cycle and the window's mean takes
    # it out. What is left: the two front feet's sinkage difference (cycle-to-cycle spread 3–4 %: √2·0.035·30 mm
    # ≈ 1.5 mm over the 400 mm track, 0.2°), the IMU's residual level error (accelerometer bias 3 mg, 0.17°) and
    # the window's lag where the cross slope changes (half a window, 1.05 s, behind a 5° change over 0.3 m = 3 s:
    # up to 1.7°, ~1.3° rms over the ~4 s it lasts). One change every 2 m (20 s):
    # √(1.3²·4/20 + 0.2² + 0.17²) ≈ 0.6°.
    attitude_roll_sd_rad: float = math.radians(0.6)
    # Cross slope tan φT under the wheel: piecewise, so a slow random walk plus a change test. Within a stretch of
    # ground it drifts by ≲0.5° (0.009) over 10 m (100 s): 0.009/√100 ≈ 0.001 per √s. Where the ground changes (5°,
    # 0.087, over the 0.3 m between two sections = 3 s: 0.087/√3 ≈ 0.05 per √s) a roll observation falls outside
    # `cross_slope_change_gate` σ of c: the covariance is opened by the innovation² and c walks at the change rate
    # until an observation is back within 1σ (filter.py, _cross_slope_change). 2σ: a 5° change is seen within about
    # a second of the window reaching it; on level ground ~1 observation in 20 passes the gate, which costs c a
    # second or two of following the roll. Why not the change rate all the time: the IR sees c as Δy·c with
    # Δy ≈ yw = 100 mm nearly constant, i.e. like b, and Δy²·0.05² = 25 mm²/s (against q_b = 0.25) lets the IR's
    # errors that are structured over the stance drag it between roll observations (slope-ssc3: 1.56 → 2.28 mm
    # fused RMSE, 2.9 mm IR-only; host/fusion/README.md).
    cross_slope_rate_sd_per_sqrt_s: float = 0.001
    cross_slope_change_rate_sd_per_sqrt_s: float = 0.05
    cross_slope_change_gate: float = 2.0
    attitude_slope_window_s: float = 2.1  # one stance cycle at 10 cm/s (stride 0.21 m)
    attitude_slope_period_s: float = 1.0  # pseudo-measurement rate (its errors are correlated over seconds)
    # Initial slopes, from the first frame's instantaneous attitude: each front hub rises and falls by
    # lL·(1 − cos α/2) = 34 mm over a stance, the two out of step: ±34 mm over the 400 mm track, ±5° of roll
    # (2.7° rms measured), less in pitch over the 450 mm wheelbase → 3° for both
    initial_slope_sd_rad: float = math.radians(3.0)
    # Initial sinkage uncertainty: uninformative, so the first IR reading sets ζ + b without moving b
    initial_sinkage_sd_mm: float = 50.0

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if k == "vision_max_theta_w_rad" and v == 0:
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"FusionNoise.{k} must be a positive number, got {v!r}")
        if not self.vision_gate_p < 1:
            raise ValueError(f"FusionNoise.vision_gate_p must be a probability in (0, 1), got {self.vision_gate_p!r}")
        if not (isinstance(self.vision_gate_run, int) and self.vision_gate_run >= 2):
            raise ValueError(f"FusionNoise.vision_gate_run must be an integer >= 2, got {self.vision_gate_run!r}")

    @property
    def vision_gate_nis(self) -> float:
        """The gate's bound on ν²/S: the chi-square (1 dof) quantile of tail probability vision_gate_p (1e-4: 15.14)."""
        return float(chi2.isf(self.vision_gate_p, 1))
