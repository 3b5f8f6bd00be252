"""Run the fusion over a recorded run (messages.jsonl + vision records), as the daemon does on line.

Vision results reach the filter `delay_s` after their capture (or at their logged arrival when the
record has `mcu_arrival_us`), in arrival order, interleaved with their own wheel's telemetry.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable

from host.fusion.filter import HISTORY_MAX_S, SinkageFusion
from host.fusion.geometry import IrGeometry
from host.fusion.level import LevelCalibration
from host.fusion.noise import FusionNoise
from host.fusion.vision_gap import DEFAULT_GAP, VisionGapModel

# Vision results reach the fusion this long (MCU time) after their capture: the bench replay's delay and, in a
# lockstep run, the daemon's fixed release delay (host/fusion/pipeline.py, EstimationPipeline.lockstep_vision).
VISION_DELAY_S = 0.3


def replay(messages: Iterable[dict], vision: Iterable[dict] = (), delay_s: float = VISION_DELAY_S,
           noise: FusionNoise | None = None, geometry: IrGeometry | None = None,
           vision_gap: VisionGapModel | None = DEFAULT_GAP, max_history_s: float = HISTORY_MAX_S,
           level: LevelCalibration | None = None) -> tuple[list[dict], list[dict], dict[int, SinkageFusion]]:
    """(FUSED records, FUSED_CYCLE records, filter per node)."""
    # per node: arrival is on that node's MCU time base, so a result is due when *its* wheel's telemetry reaches
    # it (the other wheel's records, read in receipt order, can lead by up to a second)
    pending: dict[int, list[tuple[int, int, dict]]] = {}
    for k, v in enumerate(vision):
        cap = v.get("capture_us", v.get("capture_time_us"))
        if cap is None:
            continue
        arrive = v.get("mcu_arrival_us", int(cap + delay_s * 1e6))
        pending.setdefault(int(v.get("node") or 1), []).append((int(arrive), k, v))
    for q in pending.values():
        heapq.heapify(q)
    filters: dict[int, SinkageFusion] = {}
    steps: list[dict] = []
    cycles: list[dict] = []

    def filt(node: int) -> SinkageFusion:
        if node not in filters:
            filters[node] = SinkageFusion(node, noise, geometry, vision_gap=vision_gap, max_history_s=max_history_s,
                                          level=level.offset(node) if level else None)
        return filters[node]

    for m in messages:
        kind = m.get("msg")
        if kind not in ("STATE", "STANCE_EVENT"):
            continue
        node = int(m.get("node") or 1)
        t = int(m["mcu_time_us"])
        q = pending.get(node)
        while q and q[0][0] <= t:
            _, _, v = heapq.heappop(q)
            filt(node).on_vision(v)
        if kind == "STATE":
            steps.append(filt(node).on_state(m).record())
        else:
            c = filt(node).on_stance(m)
            if c is not None:
                cycles.append(c.record())
    return steps, cycles, filters
