"""One Kalman filter per wheel: IR at 50 Hz, delayed 5 Hz vision at its capture time, slope-aware IR bias.

State x = [ζ (mm), b (mm), s = tan ψT (1), c = tan φT (1)]:
- ζ: the stance (nearest-vertical) leg's sinkage, a random walk that is slow in single-leg stance (the
  foot is planted) and fast in double-leg stance (the trailing leg is lifted out, the next one takes over);
- b: slow IR error other than the plane slopes (attitude bias, table offset, ground that is not a plane), Gauss–Markov;
- s, c: the terrain's longitudinal and cross slope under the wheel, random walks.

Measurements:
- IR (every STATE frame the gate accepts): ζ_IR = ζ + b + Δx·s + Δy·c   (Eq. 4, host/fusion/geometry.py;
  Δx, Δy are known from θW, the attitude and zIR of that frame, so the model stays linear);
- vision (`on_vision`, any time later): ζ_V = ζ·(1 + g(θW)) at the frame's capture time, the visible
  interface's gap to the true sinkage (host/fusion/vision_gap.py; ζ_V = ζ for methods it was not derived for);
- attitude slopes (1 Hz): s = tan(mean body pitch), c = tan(mean body roll) over one stance cycle, less the
  body's level offset (`LevelOffset`, host/fusion/level.py; zero unless calibrated).

Vision arrives hundreds of ms after its capture: the filter keeps `history_s` (sized from the observed vision
latency, 3–10 s) of nodes (time, measurements, posterior, transition), inserts the vision node at its capture
time and re-applies every later measurement. The per-step output is the real-time estimate; per stance cycle
the midstance sinkage comes from a Rauch–Tung–Striebel pass over the history (the cycle's event arrives about half a
cycle after its midstance, so the estimate uses the IR and vision of both halves of the stance).
"""

from __future__ import annotations

import bisect
import logging
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from host.fusion.geometry import IrGeometry, slope_offsets_mm
from host.fusion.ir_gate import FOLDBACK_WINDOW_FRAMES, IrGate
from host.fusion.level import LevelOffset
from host.fusion.noise import FusionNoise
from host.fusion.vision_gap import DEFAULT_GAP, VisionGapModel
from protocol.generated.messages import Phase

log = logging.getLogger(__name__)

VISION_STALE_S = 1.0  # no vision for this long (5 frames at 5 Hz): coasting on IR, said so in the output
HISTORY_S = 3.0  # the history kept while vision arrives promptly
HISTORY_MAX_S = 10.0  # the most it grows to for late vision (bounded memory and re-run cost: 500 nodes)
HISTORY_MARGIN = 1.5  # history = margin × the largest recent vision latency + HISTORY_PAD_S, within the bounds
HISTORY_PAD_S = 0.5
LATENCY_WINDOW = 50  # vision results (10 s at 5 Hz) whose latency sizes the history
SMOOTH_AFTER_S = 0.5  # data after the midstance used for its smoothed estimate
_U32 = 1 << 32
SLS_PHASES = (Phase.SLS_CONTACT, Phase.MIDSTANCE, Phase.SLS_PROPULSIVE)
N_STATE = 4  # ζ, b, s, c


@dataclass(eq=False)  # identity: nodes are found in the history by `in` / index
class _Node:
    t_us: int
    meas: list[tuple[str, float, np.ndarray, float]]  # (kind, z, H row, R)
    x: np.ndarray = field(default_factory=lambda: np.zeros(N_STATE))
    P: np.ndarray = field(default_factory=lambda: np.eye(N_STATE))
    F: np.ndarray = field(default_factory=lambda: np.eye(N_STATE))
    Q: np.ndarray = field(default_factory=lambda: np.zeros((N_STATE, N_STATE)))
    vision: bool = False
    dls: bool = False  # double-leg stance (or unknown phase) at this frame: fast sinkage changes allowed
    ir_distance_mm: float | None = None
    theta_w_rad: float | None = None
    dy_mm: float | None = None  # Δy of this frame (geometry.py)
    cross_changing: bool = False  # after this node: the cross slope is changing (filter._cross_slope_change)
    gate_nu: float = 0.0  # the vision innovation ν at this node when the gate decided (filter._gate_vision)
    reopen: bool = False  # open ζ and b by gate_nu² before this node's vision (the first of a run taken as a jump)


@dataclass
class FusedStep:
    node: int | None
    mcu_time_us: int
    sinkage_mm: float
    sinkage_var_mm2: float
    ir_error_mm: float  # estimated IR error of this frame: b + Δx·s + Δy·c (+ the level offset's, level.py)
    ir_bias_mm: float  # b
    terrain_pitch_deg: float
    terrain_roll_deg: float
    ir_used: bool
    ir_reject: str | None
    vision_age_s: float | None  # since the capture of the newest vision measurement applied (None: never)
    vision_stale: bool  # vision was seen but none for VISION_STALE_S: coasting on IR
    vision_rejected_gate: int = 0  # vision results the innovation gate has left out so far (this wheel)

    def record(self) -> dict:
        return {"msg": "FUSED", "node": self.node, "mcu_time_us": self.mcu_time_us,
                "sinkage_mm": round(self.sinkage_mm, 4), "sinkage_var_mm2": round(self.sinkage_var_mm2, 5),
                "ir_error_mm": round(self.ir_error_mm, 4), "ir_bias_mm": round(self.ir_bias_mm, 4),
                "terrain_pitch_deg": round(self.terrain_pitch_deg, 3),
                "terrain_roll_deg": round(self.terrain_roll_deg, 3),
                "ir_used": self.ir_used, "ir_reject": self.ir_reject,
                "vision_age_s": None if self.vision_age_s is None else round(self.vision_age_s, 3),
                "vision_stale": self.vision_stale, "vision_rejected_gate": self.vision_rejected_gate}


@dataclass
class FusedCycle:
    node: int | None
    cycle: int
    midstance_time_us: int  # unwrapped, on the same time base as the STATE records
    sinkage_mm: float
    sinkage_var_mm2: float
    ir_midstance_mm: float | None  # the MCU's own (IR) midstance sinkage, for comparison
    leg_index: int
    vision_updates: int  # vision measurements inside the smoothing window around the midstance
    flags: int

    def record(self) -> dict:
        return {"msg": "FUSED_CYCLE", "node": self.node, "cycle": self.cycle,
                "midstance_time_us": self.midstance_time_us, "sinkage_mm": round(self.sinkage_mm, 4),
                "sinkage_var_mm2": round(self.sinkage_var_mm2, 5), "ir_midstance_mm": self.ir_midstance_mm,
                "leg_index": self.leg_index, "vision_updates": self.vision_updates, "flags": self.flags}


class SinkageFusion:
    """Per-wheel fusion. Feed it the daemon's records (dicts with the STATE / STANCE_EVENT fields and the
    unwrapped `mcu_time_us`) and vision results (host/vision/README.md: `node`, `capture_us` on the node's MCU
    time base, `sinkage_mm` or null, `quality`)."""

    def __init__(self, node: int | None = None, noise: FusionNoise | None = None,
                 geometry: IrGeometry | None = None, history_s: float = HISTORY_S, min_vision_quality: float = 0.5,
                 n_legs: int = 5, vision_gap: VisionGapModel | None = DEFAULT_GAP,
                 max_history_s: float = HISTORY_MAX_S, level: LevelOffset | None = None):
        self.node = node
        self.level = level or LevelOffset()  # the body's attitude on level ground, taken off the attitude slopes
        # the visible interface of the methods it names: ζ_V = ζ·(1 + g(θW)); other results (and None): ζ_V = ζ
        self.vision_gap = vision_gap
        self.noise = noise or FusionNoise()
        self.geo = geometry or IrGeometry()
        self.history_s = history_s  # current size; grows with the observed vision latency up to max_history_s
        self.min_history_s = history_s
        self.max_history_s = max(history_s, max_history_s)
        self._latencies_s: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self.min_vision_quality = min_vision_quality
        self.gate = IrGate()
        self._chord_mm = 2 * self.geo.leg_length_mm * math.sin(math.pi / n_legs)
        self.kf = KalmanFilter(dim_x=N_STATE, dim_z=1)
        self.history: list[_Node] = []
        self._pitch_window: deque[tuple[int, float, float]] = deque()  # (t, pitch, roll)
        self._next_attitude_us: int | None = None
        self._last_step: int | None = None
        self._last_vision_us: int | None = None
        self._pending_vision: list[tuple[int, float, str | None]] = []
        self.counts: dict[str, int] = {"states": 0, "ir_updates": 0, "vision_applied": 0, "vision_rejected": 0,
                                       "vision_rejected_gate": 0, "vision_gate_jumps": 0, "vision_too_old": 0,
                                       "vision_pending": 0, "vision_off_midstance": 0,
                                       "discontinuities": 0, "cross_slope_changes": 0, "cycles": 0,
                                       "cycles_unresolved": 0, "stale_episodes": 0}
        self._stale = False
        self._cross_changing = False  # the cross slope is changing (a roll observation beyond the gate)
        self._rerunning = False
        self._initialised = False
        self._gate_nis = self.noise.vision_gate_nis
        self._gate_run: list[_Node] = []  # the vision nodes the gate rejected in a row (capture order), newest last

    # ------------------------------------------------------------------ model
    def _transition(self, dt_s: float, dls: bool = False) -> tuple[np.ndarray, np.ndarray]:
        n = self.noise
        if dls:
            lift_var = self._chord_mm ** 2 * (self.kf.x[2] ** 2 + self.kf.P[2, 2])
            q = (lift_var + n.dls_foot_difference_sd_mm ** 2) / n.dls_duration_s
        else:
            q = n.sls_sinkage_rate_var_mm2_s
        a = math.exp(-dt_s / n.ir_bias_tau_s)
        F = np.eye(N_STATE)
        F[1, 1] = a
        q_c = n.cross_slope_change_rate_sd_per_sqrt_s if self._cross_changing else n.cross_slope_rate_sd_per_sqrt_s
        Q = np.diag([q * dt_s, n.ir_bias_sd_mm ** 2 * (1.0 - a * a), n.slope_rate_sd_per_sqrt_s ** 2 * dt_s,
                     q_c ** 2 * dt_s])
        return F, Q

    def _init_state(self, z0: float | None, pitch: float) -> None:
        # ζ's prior is uninformative (centred on the first IR reading, which is then applied as a measurement, not
        # counted twice) and independent of b's prior N(0, σ_b²): the IR measures only ζ + b, so whatever it reads
        # goes to ζ and b keeps its prior until vision observes it. A prior ζ ~ N(z0, σ_IR² + σ_b²) instead was a
        # second, b-free reading of ζ: the IR's later departures from its first (noisy) frame were split about
        # half into b, which then stayed (τ_b = 200 s) and shifted the IR-only fused level by ~1 mm.
        # The slopes until the first window's mean a stance cycle later: s from this one frame's pitch, c level (0). One
        # frame's roll is no estimate of the cross slope: the hubs' rise and fall puts ±5° on it (2.7° rms), more than
        # the cross slopes themselves, and Δy·c goes straight into ζ (a 2.6° first roll put −4.6 mm on the first
        # cycle). Both as wide as that oscillation (noise.py, initial_slope_sd_rad).
        n = self.noise
        self.kf.x = np.array([z0 if z0 is not None else 0.0, 0.0, math.tan(pitch - self.level.pitch_rad), 0.0])
        self.kf.P = np.diag([n.initial_sinkage_sd_mm ** 2, n.ir_bias_sd_mm ** 2,
                             math.tan(n.initial_slope_sd_rad) ** 2, math.tan(n.initial_slope_sd_rad) ** 2])
        self._initialised = True

    def _apply(self, node: _Node, prev_t_us: int | None, first_meas: int = 0) -> None:
        """Predict from prev_t_us to the node, apply its measurements (from first_meas on), store the posterior."""
        if prev_t_us is not None:
            dt = (node.t_us - prev_t_us) / 1e6
            F, Q = self._transition(max(dt, 0.0), node.dls)
            self.kf.predict(F=F, Q=Q)
            node.F, node.Q = F, Q
        for k, (kind, z, H, R) in enumerate(node.meas):
            if k < first_meas:
                continue
            if kind == "attitude_roll":
                self._cross_slope_change(z, R, node.dy_mm)
            elif kind == "vision_new":  # first application, at its capture time: the gate decides, once
                kind = self._gate_vision(node, z, H, R)
                node.meas[k] = (kind, z, H, R)
            if kind == "vision_gated":
                continue
            if kind == "vision" and node.reopen:
                self.kf.P = self.kf.P + node.gate_nu ** 2 * np.diag([1.0, 1.0, 0.0, 0.0])
            self.kf.update(np.array([z]), R=np.array([[R]]), H=H.reshape(1, N_STATE))
        node.x = self.kf.x.copy()
        node.P = self.kf.P.copy()
        node.cross_changing = self._cross_changing

    def _cross_slope_change(self, z: float, r: float, dy_mm: float | None) -> None:
        """A roll observation beyond the gate from c: the terrain's cross slope changed (it is piecewise: constant over
        a stretch of ground, changing where the ground does). The covariance is opened by the innovation² along the
        direction that keeps the IR's prediction ζ + Δy·c (the sinkage the IR already reads, a change in which ζ took
        during double-leg stance) and c walks at the change rate until an observation falls within 1σ: so this and the
        next observations set c and take Δy·Δc off ζ, instead of the slow drift q_c (noise.py) taking many seconds."""
        nu = z - self.kf.x[3]
        s2 = self.kf.P[3, 3] + r
        if nu * nu > self.noise.cross_slope_change_gate ** 2 * s2:
            if not self._cross_changing and not self._rerunning:
                self.counts["cross_slope_changes"] += 1
            self._cross_changing = True
            v = np.array([-(self.geo.ir_y_mm if dy_mm is None else dy_mm), 0.0, 0.0, 1.0])
            self.kf.P = self.kf.P + nu * nu * np.outer(v, v)
        elif nu * nu < s2:
            self._cross_changing = False

    def _gate_vision(self, node: _Node, z: float, H: np.ndarray, r: float) -> str:
        """The vision innovation gate at the capture time: ν²/S against the chi-square bound (noise.py,
        vision_gate_p). Returns the measurement's kind from now on, "vision" or "vision_gated"; decided once, so a
        re-run of the history (a later insertion, a retraction) keeps it."""
        nu = z - float(H @ self.kf.x)
        s2 = float(H @ self.kf.P @ H) + r
        node.gate_nu = nu
        if nu * nu <= self._gate_nis * s2:
            self._gate_run.clear()
            return "vision"
        if self._gate_run and (self._gate_run[-1].gate_nu > 0) != (nu > 0):
            self._gate_run.clear()  # a run is of one sign: a jump moves every later result the same way
        self._gate_run.append(node)
        self.counts["vision_rejected_gate"] += 1
        log.info("fusion node %s: vision %.1f mm at %.3f s gated (innovation %+.1f mm, ν²/S %.0f > %.1f)", self.node,
                 z, node.t_us / 1e6, nu, nu * nu / s2, self._gate_nis)
        return "vision_gated"

    def _accept_gate_run(self) -> int | None:
        """vision_gate_run rejections in a row (one sign): a real change the prior did not expect (a soil step the IR
        did not show, a re-initialisation the estimate missed). They are applied after all, from the first of them
        still in the history, with ζ and b opened by its ν² (vision sets the sinkage, the IR's disagreement goes to
        b). Returns the history index to re-run from, or None."""
        if len(self._gate_run) < self.noise.vision_gate_run:
            return None
        kept = [nd for nd in self._gate_run if nd in self.history[1:]]  # (node 0 is never re-run)
        self._gate_run.clear()
        if not kept:
            return None
        self.counts["vision_gate_jumps"] += 1
        log.info("fusion node %s: %d vision results gated in a row from %.3f s: taken as a jump, ζ and b re-opened",
                 self.node, len(kept), kept[0].t_us / 1e6)
        for nd in kept:
            nd.meas = [(("vision" if m[0] == "vision_gated" else m[0]),) + m[1:] for m in nd.meas]
            self.counts["vision_rejected_gate"] -= 1
            self.counts["vision_applied"] += 1
        kept[0].reopen = True
        return self.history.index(kept[0])

    def _rerun_from(self, i: int) -> None:
        """Re-apply nodes i.. from the posterior of node i-1 (after an insertion or a retraction)."""
        i = max(i, 1)
        start = self.history[i - 1]
        self.kf.x, self.kf.P, self._cross_changing = start.x.copy(), start.P.copy(), start.cross_changing
        self._rerunning = True
        try:
            for k in range(i, len(self.history)):
                self._apply(self.history[k], self.history[k - 1].t_us)
        finally:
            self._rerunning = False

    def _discontinuity(self, why: str) -> None:
        self.counts["discontinuities"] += 1
        log.info("fusion node %s: %s: history cleared, estimate kept", self.node, why)
        self.history.clear()
        self._gate_run.clear()
        self._pitch_window.clear()
        self._pending_vision.clear()
        self._next_attitude_us = None
        self.gate.reset()

    # ------------------------------------------------------------------ inputs
    def on_state(self, rec: dict) -> FusedStep:
        t_us = int(rec["mcu_time_us"])
        step = rec.get("step")
        if self.history and (t_us <= self.history[-1].t_us or (step is not None and self._last_step is not None
                                                                 and step < self._last_step)):
            self._discontinuity("MCU time or step went backwards (reset)")
        self._last_step = step
        self.counts["states"] += 1
        roll, pitch = float(rec["roll_rad"]), float(rec["pitch_rad"])
        tw = rec.get("theta_w_rad")
        zir = rec.get("ir_distance_mm")
        sink = rec.get("ir_sinkage_mm")
        finite = all(v is not None and math.isfinite(v) for v in (roll, pitch, tw, zir, sink))
        verdict = self.gate.check(int(rec.get("fault_flags") or 0), int(rec.get("ir_adc") or 0),
                                  sink if finite else None, zir if finite else None)
        dx = dy = 0.0
        meas: list[tuple[str, float, np.ndarray, float]] = []
        if finite:
            dx, dy = slope_offsets_mm(self.geo, tw, roll, pitch, zir)
        # the IMU's level error δ is in the firmware's Eq. 3 as well (its attitude places the IR spot): ζ_IR errs
        # by Δx·δψ + Δy·δφ (∂(spot − tip height)/∂ψ = Δx, /∂φ = Δy), known once δ is calibrated
        level_mm = dx * self.level.pitch_rad + dy * self.level.roll_rad
        if verdict.usable:
            meas.append(("ir", float(sink) - level_mm, np.array([1.0, 1.0, dx, dy]), self.noise.ir_sd_mm ** 2))
        # attitude slope pseudo-measurements (body pitch and roll, less the level offset)
        if math.isfinite(pitch) and math.isfinite(roll):
            self._pitch_window.append((t_us, pitch, roll))
            w_us = self.noise.attitude_slope_window_s * 1e6
            while self._pitch_window and self._pitch_window[0][0] < t_us - w_us:
                self._pitch_window.popleft()
            if self._next_attitude_us is None:
                self._next_attitude_us = t_us + int(w_us)  # a full window first
            elif t_us >= self._next_attitude_us:
                self._next_attitude_us = t_us + int(self.noise.attitude_slope_period_s * 1e6)
                n_w = len(self._pitch_window)
                mean_pitch = sum(p for _, p, _ in self._pitch_window) / n_w - self.level.pitch_rad
                mean_roll = sum(r for _, _, r in self._pitch_window) / n_w - self.level.roll_rad
                meas.append(("attitude", math.tan(mean_pitch), np.array([0.0, 0.0, 1.0, 0.0]),
                             math.tan(self.noise.attitude_slope_sd_rad) ** 2))
                meas.append(("attitude_roll", math.tan(mean_roll), np.array([0.0, 0.0, 0.0, 1.0]),
                             math.tan(self.noise.attitude_roll_sd_rad) ** 2))
        if not self._initialised:
            self._init_state(float(sink) if verdict.usable else None, pitch if math.isfinite(pitch) else 0.0)
        node = _Node(t_us, meas, dls=int(rec.get("phase") or 0) not in SLS_PHASES,
                     ir_distance_mm=zir if finite else None, theta_w_rad=tw if finite else None,
                     dy_mm=dy if finite else None)
        prev = self.history[-1].t_us if self.history else None
        if prev is None:
            # first node after start or a discontinuity: measurements on the carried-over state
            self._apply(node, None)
        else:
            self._apply(node, prev)
        self.history.append(node)
        if verdict.usable:
            self.counts["ir_updates"] += 1
        if verdict.reason == "stuck" and verdict.stuck_since:
            self._retract_ir(verdict.stuck_since)
        elif verdict.reason == "below_range":
            self._retract_ir(FOLDBACK_WINDOW_FRAMES, lambda nd: self.gate.near_foldback(nd.ir_distance_mm),
                             "near_foldback")
        self._apply_pending(t_us)
        self._trim(t_us)
        return self._output(node, verdict.usable, verdict.reason, dx, dy, level_mm)

    def _retract_ir(self, n_back: int, which=None, reason: str = "stuck") -> None:
        """Remove the IR updates of (some of) the last n_back frames before this one and re-run."""
        first = max(0, len(self.history) - 1 - n_back)
        changed = None
        for k in range(first, len(self.history) - 1):
            nd = self.history[k]
            if which is not None and not which(nd):
                continue
            kept = [m for m in nd.meas if m[0] != "ir"]
            if len(kept) != len(nd.meas):
                nd.meas = kept
                self.counts["ir_updates"] -= 1
                self.gate.rejected[reason] = self.gate.rejected.get(reason, 0) + 1
                changed = k if changed is None else changed
        if changed is not None and changed > 0:
            self._rerun_from(changed)

    def on_vision(self, rec: dict) -> str | None:
        """Apply one vision result. Returns None when applied (or queued), else the reason it was not."""
        sink = rec.get("sinkage_mm")
        t = rec.get("capture_us", rec.get("capture_time_us"))  # host/vision/README.md names it capture_us
        q = rec.get("quality", 1.0)
        if sink is None or t is None or not math.isfinite(float(sink)):
            self.counts["vision_rejected"] += 1
            return "no sinkage"
        if q is None or not q >= self.min_vision_quality:
            self.counts["vision_rejected"] += 1
            return f"quality {q} < {self.min_vision_quality}"
        t_us = int(t)
        if self.history:
            self._size_history((self.history[-1].t_us - t_us) / 1e6)
        if self._last_vision_us is None or t_us > self._last_vision_us:
            self._last_vision_us = t_us  # vision is alive (whether or not this frame is used)
        if not self.history or t_us > self.history[-1].t_us:
            # captured after the newest telemetry frame (telemetry lagging): apply when it catches up
            self._pending_vision.append((t_us, float(sink), rec.get("method")))
            self.counts["vision_pending"] += 1
            return None
        return self._insert_vision(t_us, float(sink), rec.get("method"))

    def _size_history(self, latency_s: float) -> None:
        """Size the history from the observed vision latency (arrival on the telemetry clock − capture), bounded."""
        self._latencies_s.append(max(0.0, latency_s))
        want = HISTORY_MARGIN * max(self._latencies_s) + HISTORY_PAD_S
        self.history_s = min(self.max_history_s, max(self.min_history_s, want))

    def _insert_vision(self, t_us: int, sink: float, method: str | None = None) -> str | None:
        if t_us < self.history[0].t_us:
            self.counts["vision_too_old"] += 1
            return "older than the history"
        times = [nd.t_us for nd in self.history]
        i = bisect.bisect_left(times, t_us)
        near = self._nearest_with_theta(i, t_us)
        # "vision_new": the gate decides at its first application (filter._gate_vision)
        if self.vision_gap is None or not self.vision_gap.applies_to(method):
            meas = ("vision_new", sink, np.array([1.0, 0.0, 0.0, 0.0]), self.noise.vision_sd_mm ** 2)
        else:  # the visible interface: ζ_V = ζ·(1 + g(θW)) (host/fusion/vision_gap.py)
            gain = self.vision_gap.gain(near.theta_w_rad)
            meas = ("vision_new", sink, np.array([gain, 0.0, 0.0, 0.0]), self.noise.vision_sd_mm ** 2)
        if self.noise.vision_max_theta_w_rad and near.theta_w_rad is not None and \
                abs(near.theta_w_rad) > self.noise.vision_max_theta_w_rad:
            self.counts["vision_off_midstance"] += 1
            return "leg too far from vertical"
        if i < len(self.history) and self.history[i].t_us == t_us:
            node = self.history[i]
            node.meas.append(meas)
            node.vision = True
        else:
            node = _Node(t_us, [meas], vision=True)
            self.history.insert(i, node)
        if i == 0:  # the oldest node: its prior is gone, its posterior is kept: the vision on top (sequential update)
            self.kf.x, self.kf.P, self._cross_changing = node.x.copy(), node.P.copy(), node.cross_changing
            self._apply(node, None, first_meas=len(node.meas) - 1)
        self._rerun_from(i)
        if node.meas[-1][0] == "vision_gated":
            first = self._accept_gate_run()
            if first is None:
                return "innovation gate"
            self._rerun_from(first)
            return None
        self.counts["vision_applied"] += 1
        return None

    def _nearest_with_theta(self, i: int, t_us: int) -> _Node:
        """The telemetry node nearest t_us (around index i) that knows θW, else the node at i."""
        h = self.history
        cands = [h[k] for k in range(max(0, i - 2), min(len(h), i + 2)) if h[k].theta_w_rad is not None]
        if not cands:
            return h[min(i, len(h) - 1)]
        return min(cands, key=lambda nd: abs(nd.t_us - t_us))

    def _apply_pending(self, now_us: int) -> None:
        if not self._pending_vision:
            return
        ready = [p for p in self._pending_vision if p[0] <= now_us]
        self._pending_vision = [p for p in self._pending_vision if p[0] > now_us]
        for t_us, sink, method in ready:
            self._insert_vision(t_us, sink, method)

    def _trim(self, now_us: int) -> None:
        limit = now_us - int(self.history_s * 1e6)
        k = 0
        while k < len(self.history) - 1 and self.history[k].t_us < limit:
            k += 1
        if k:
            del self.history[:k]

    def _output(self, node: _Node, ir_used: bool, reason: str | None, dx: float, dy: float,
                level_mm: float = 0.0) -> FusedStep:
        x, P = self.history[-1].x, self.history[-1].P
        age = None if self._last_vision_us is None else (node.t_us - self._last_vision_us) / 1e6
        stale = age is not None and age > VISION_STALE_S
        if stale and not self._stale:
            self.counts["stale_episodes"] += 1
            log.warning("fusion node %s: no vision for %.1f s: coasting on IR (variance growing)", self.node, age)
        self._stale = stale
        ir_error = float(x[1] + dx * x[2] + dy * x[3] + level_mm)
        return FusedStep(self.node, node.t_us, float(x[0]), float(P[0, 0]), ir_error, float(x[1]),
                         math.degrees(math.atan(x[2])), math.degrees(math.atan(x[3])), ir_used, reason, age, stale,
                         self.counts["vision_rejected_gate"])

    # ------------------------------------------------------------------ per stance cycle
    def on_stance(self, rec: dict) -> FusedCycle | None:
        """A STANCE_EVENT: the fused midstance sinkage (RTS-smoothed over the history) and its variance."""
        t_rec = int(rec["mcu_time_us"])
        mid_wrapped = int(rec["midstance_time_us"])
        mid_us = t_rec - ((t_rec % _U32 - mid_wrapped) % _U32)
        h = self.history
        if len(h) < 2 or not h[0].t_us <= mid_us <= h[-1].t_us:
            self.counts["cycles_unresolved"] += 1
            return None
        times = [nd.t_us for nd in h]
        i = bisect.bisect_right(times, mid_us) - 1  # h[i].t <= mid < h[i+1].t
        i = min(max(i, 0), len(h) - 2)
        start = max(0, i - 1)
        # fixed interval [midstance - 1 node, midstance + SMOOTH_AFTER_S]: the smoother given the data up to the
        # end of that interval (bounded cost per cycle: ~25 nodes instead of the whole history)
        end = bisect.bisect_right(times, mid_us + int(SMOOTH_AFTER_S * 1e6))
        end = max(end, i + 2)
        xs = np.array([nd.x for nd in h[start:end]])
        ps = np.array([nd.P for nd in h[start:end]])
        fs = np.array([nd.F for nd in h[start:end]])
        qs = np.array([nd.Q for nd in h[start:end]])
        xsm, psm, _, _ = self.kf.rts_smoother(xs, ps, fs, qs)
        a, b = i - start, i - start + 1
        ta, tb = h[i].t_us, h[i + 1].t_us
        u = 0.0 if tb == ta else (mid_us - ta) / (tb - ta)
        z = (1 - u) * xsm[a, 0] + u * xsm[b, 0]
        var = (1 - u) * psm[a, 0, 0] + u * psm[b, 0, 0]
        lo, hi = mid_us - 0.6e6, mid_us + 0.6e6
        nvis = sum(1 for nd in h if nd.vision and lo <= nd.t_us <= hi and any(m[0] == "vision" for m in nd.meas))
        self.counts["cycles"] += 1
        ir_mid = rec.get("midstance_sinkage_mm")
        return FusedCycle(self.node, int(rec.get("cycle", 0)), mid_us, float(z), float(var),
                          None if ir_mid is None else float(ir_mid), int(rec.get("leg_index", 0)), nvis,
                          int(rec.get("flags", 0)))

    def stats(self) -> dict:
        lat = sorted(self._latencies_s)
        return {"node": self.node, **self.counts, "ir_rejected": dict(self.gate.rejected),
                "history_s": round(self.history_s, 3),
                "vision_latency_s": {"max": round(lat[-1], 3), "p50": round(lat[len(lat) // 2], 3)} if lat else None}
