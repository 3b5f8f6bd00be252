"""The daemon's estimation stages: per wheel, fusion (FUSED per STATE, FUSED_CYCLE per STANCE_EVENT) then
trafficability (TRAFFIC per cycle). Records in, records out — the same code runs on line in the daemon
and off line over a recorded run.

Vision results come from the camera threads (`on_vision` is thread-safe: a queue drained on the
telemetry thread before the next frame), as host/vision/README.md gives them:
`{node, capture_us, sinkage_mm | null, quality}`.

Lockstep (`wheelsink run`, `lockstep_vision`): results are released at a fixed MCU-time delay instead of on
arrival, so a run is deterministic however far the vision threads lag the simulator. Before a node's
telemetry at MCU time t the pipeline waits (wall clock, bounded, counted when it expires) until that node's
vision stage has emitted everything captured up to t - VISION_DELAY_S, then applies exactly those results in
capture order. No deadlock: the vision stage only waits for pitch telemetry past a capture time, and the
captures it needs are at most one camera period after t - D, before the telemetry already handled.
"""

from __future__ import annotations

import heapq
import logging
import queue
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from host.fusion.filter import SinkageFusion
from host.fusion.level import LevelCalibration
from host.fusion.noise import FusionNoise
from host.fusion.replay import VISION_DELAY_S
from host.fusion.vision_gap import DEFAULT_GAP, VisionGapModel
from host.traffic.config import TrafficConfig, load_config
from host.traffic.model import EtaModel
from host.traffic.stage import TrafficStage

log = logging.getLogger(__name__)

# The live percentiles in daemon_stats.json are over the newest frames only: the lists had grown by a float per
# STATE frame for the daemon's life (~8 M a day) and were sorted every second on the telemetry thread.
# Whole-run figures: `wheelsink score` from the FUSED records' latency_ms.
STATS_WINDOW_FRAMES = 30_000  # 5 min of two wheels at 50 Hz


class EstimationPipeline:
    def __init__(self, config: TrafficConfig | None = None, model: EtaModel | None = None,
                 noise: FusionNoise | None = None, emit: Callable[[dict], None] | None = None,
                 vision_gap: VisionGapModel | None = DEFAULT_GAP, level: LevelCalibration | None = None):
        self.cfg = config or TrafficConfig()
        self.level = level  # the IMU's level offset per node (host/fusion/level.py); None: zero
        self.vision_gap = vision_gap  # vision's measurement model (host/fusion/vision_gap.py)
        self.vision_gap_source = ("DEFAULT_GAP" if vision_gap is DEFAULT_GAP
                                  else None if vision_gap is None else "given")
        self.model = model
        self.noise = noise
        self.emit = emit or (lambda rec: None)
        self.fusion: dict[str, SinkageFusion] = {}
        self.traffic: dict[str, TrafficStage] = {}
        self._node_key: dict[int, str] = {}
        self._vision: queue.SimpleQueue[dict] = queue.SimpleQueue()
        self._slip: dict[int, float] = {}
        self.latency_ms: deque[float] = deque(maxlen=STATS_WINDOW_FRAMES)  # frame read -> fused estimate out
        self.latency_n = 0
        self.latency_max_ms: float | None = None
        # this pipeline's own time per STATE frame (vision re-application included)
        self.process_ms: deque[float] = deque(maxlen=STATS_WINDOW_FRAMES)
        self.vision_unmatched = 0
        # lockstep release (lockstep_vision): the vision stages' progress, the delay, the wait bound
        self._progress = None
        self._delay_us = int(round(VISION_DELAY_S * 1e6))
        self._wait_s = 1.0
        self._held: dict[int, list[tuple[int, int, dict]]] = {}  # node -> heap of (capture_us, seq, record)
        self._held_seq = 0
        self._last_t: dict[int, int] = {}
        self._stalled: dict[int, int | None] = {}  # node -> progress mark when a wait expired (not waited again)
        self.vision_waits = 0
        self.vision_waits_expired = 0
        self.log = None  # a JsonlLog set by attach()
        self.latest: dict[str, dict] = {}  # per wheel: the newest "fused", "traffic", "vision" records (live view)

    @classmethod
    def from_files(cls, config_path: str | Path | None = None, model_path: str | Path | None = None,
                   vision_gap_path: str | Path | None = None, level_path: str | Path | None = None,
                   **kw) -> EstimationPipeline:
        """Raises host.traffic.ConfigError / ModelError, host.fusion.vision_gap.GapFileError,
        host.fusion.level.LevelFileError with a one-line reason. Without a vision-gap file: DEFAULT_GAP; without a
        level file: no level offset."""
        cfg = load_config(Path(config_path)) if config_path else TrafficConfig()
        model = None
        if model_path:
            model = EtaModel.load(Path(model_path), cfg.mass_kg, cfg.radius_m, cfg.model_kind)
        if vision_gap_path:
            kw["vision_gap"] = VisionGapModel.load(vision_gap_path)
        if level_path:
            kw["level"] = LevelCalibration.load(level_path)
        pipe = cls(cfg, model, **kw)
        if vision_gap_path:
            pipe.vision_gap_source = str(vision_gap_path)
        return pipe

    def _stages(self, key: str, node: int | None) -> tuple[SinkageFusion, TrafficStage]:
        f = self.fusion.get(key)
        if f is None:
            f = self.fusion[key] = SinkageFusion(node, self.noise, self.cfg.geometry, vision_gap=self.vision_gap,
                                                 level=self.level.offset(node) if self.level else None)
            self.traffic[key] = TrafficStage(node, self.cfg, self.model)
        if node is not None:
            f.node = self.traffic[key].node = node
            self._node_key[node] = key
        return f, self.traffic[key]

    def lockstep_vision(self, progress, delay_s: float = VISION_DELAY_S, wait_s: float = 1.0) -> None:
        """Release vision results at capture + delay_s (MCU time), waiting up to wait_s (wall clock) per telemetry
        record for `progress` (host.vision.stage.VisionProgress: wait_past(node, t_us, timeout_s), mark(node)).
        The wait stays under the simulator's 2 s pty write timeout (hil_sim/link.py), so no byte is dropped."""
        self._progress = progress
        self._delay_us = int(round(delay_s * 1e6))
        self._wait_s = wait_s

    def _release_vision(self, node: int | None, t_us: int | None) -> None:
        """Lockstep: wait for the node's vision up to t - D, then apply its held results captured by then."""
        if node is None or t_us is None:
            self._drain_vision()
            return
        due = int(t_us) - self._delay_us
        mark = self._progress.mark(node)
        if mark is not None and mark < due and self._stalled.get(node, -2) != mark:
            self.vision_waits += 1
            if not self._progress.wait_past(node, due, self._wait_s):
                self.vision_waits_expired += 1
                self._stalled[node] = self._progress.mark(node)  # stalled: do not wait again until it moves
        self._drain_vision()
        q = self._held.get(node)
        flush = node in self._last_t and t_us < self._last_t[node]  # the MCU clock restarted: release all
        self._last_t[node] = int(t_us)
        while q and (flush or q[0][0] <= due):
            self._apply_vision(heapq.heappop(q)[2])

    # ------------------------------------------------------------------ inputs
    def on_vision(self, rec: dict) -> None:
        """Any thread. rec: node, capture_us (MCU time base), sinkage_mm or None, quality; optional slip."""
        self._vision.put(rec)

    def _drain_vision(self) -> None:
        while True:
            try:
                rec = self._vision.get_nowait()
            except queue.Empty:
                return
            cap = rec.get("capture_us", rec.get("capture_time_us"))
            if self._progress is not None and cap is not None and rec.get("node") is not None:
                self._held_seq += 1
                heapq.heappush(self._held.setdefault(rec["node"], []), (int(cap), self._held_seq, rec))
                continue
            self._apply_vision(rec)

    def _apply_vision(self, rec: dict) -> None:
        node = rec.get("node")
        key = self._node_key.get(node) if node is not None else None
        if key is None:
            self.vision_unmatched += 1
            return
        if rec.get("slip") is not None:
            self._slip[node] = float(rec["slip"])
        self.fusion[key].on_vision(rec)
        self.latest.setdefault(key, {})["vision"] = rec

    def on_record(self, key: str, rec: dict, rx_perf_s: float | None = None) -> None:
        """A decoded STATE / STANCE_EVENT record of wheel `key` (the daemon's record: node, mcu_time_us, fields)."""
        kind = rec.get("msg")
        if kind not in ("STATE", "STANCE_EVENT"):
            return
        if self._progress is None:
            t_in = time.perf_counter()
            self._drain_vision()
            f, tr = self._stages(key, rec.get("node"))
        else:
            f, tr = self._stages(key, rec.get("node"))
            self._release_vision(rec.get("node"), rec.get("mcu_time_us"))  # waits: not the pipeline's own time
            t_in = time.perf_counter()
        if kind == "STATE":
            step = f.on_state(rec)
            out = step.record()
            now = time.perf_counter()
            self.process_ms.append((now - t_in) * 1e3)
            if rx_perf_s is not None:
                lat = (now - rx_perf_s) * 1e3
                self.latency_ms.append(lat)
                self.latency_n += 1
                self.latency_max_ms = lat if self.latency_max_ms is None else max(self.latency_max_ms, lat)
                out["latency_ms"] = round(lat, 4)
            self.latest.setdefault(key, {})["fused"] = out
            self.emit(out)
            return
        if rec.get("flags", 0) & 0x02:
            tr.reset()  # first cycle after an MCU reset
        cyc = f.on_stance(rec)
        if cyc is None:
            return
        crec = cyc.record()
        crec["mcu_time_us"] = rec["mcu_time_us"]  # when the cycle's event arrived (its midstance is earlier)
        self.emit(crec)
        trec = tr.on_cycle(crec, self._slip.get(rec.get("node")))
        trec["mcu_time_us"] = rec["mcu_time_us"]
        self.latest.setdefault(key, {})["traffic"] = trec
        self.emit(trec)

    def close(self) -> None:
        if self.log is not None:
            self.log.close()
            self.log = None

    def stats(self) -> dict:
        def pct(v: list[float], p: float) -> float | None:  # v sorted
            return None if not v else round(v[min(len(v) - 1, int(p / 100 * len(v)))], 4)

        lat, proc = sorted(self.latency_ms), sorted(self.process_ms)

        return {"fusion": {k: f.stats() for k, f in self.fusion.items()},
                "traffic": {k: t.counts for k, t in self.traffic.items()},
                "vision_unmatched": self.vision_unmatched,
                "vision_release": None if self._progress is None else {
                    "delay_s": self._delay_us / 1e6, "waits": self.vision_waits,
                    "waits_expired": self.vision_waits_expired,
                    "held": sum(len(q) for q in self._held.values())},
                "latency_ms": {"p50": pct(lat, 50), "p99": pct(lat, 99), "max": self.latency_max_ms,
                               "n": self.latency_n, "window": len(lat)},
                "process_ms": {"p50": pct(proc, 50), "p99": pct(proc, 99)},
                "model": None if self.model is None else self.model.source,
                "vision_gap": self.vision_gap_source,
                "level": None if self.level is None else self.level.source}


def attach(daemon, pipeline: EstimationPipeline, log_path: Path | None = None) -> None:
    """Run the pipeline on the daemon's telemetry thread; its records go to `log_path` (JSON lines, beside the
    daemon's messages.jsonl: `estimates.jsonl`), closed with the daemon."""
    from host.record.jsonl import JsonlLog, json_safe

    out = JsonlLog(Path(log_path)) if log_path else None

    def emit(rec: dict) -> None:
        if out is not None:
            out.write({k: json_safe(v) for k, v in rec.items()})

    pipeline.emit = emit
    pipeline.log = out

    def on_message(link, frame) -> None:
        msg = frame.msg
        if msg.NAME not in ("STATE", "STANCE_EVENT"):
            return
        rec = {"node": link.node_id, "mcu_time_us": link.last_mcu_time_us, "msg": msg.NAME, **msg.to_dict()}
        pipeline.on_record(link.name, rec, daemon.rx_perf_s)

    from host.daemon.stages import FunctionStage

    daemon.add_stage(FunctionStage("estimation", on_message=on_message))
    daemon.estimation = pipeline
