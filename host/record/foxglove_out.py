"""MCAP recording and the live Foxglove WebSocket of the daemon's messages and estimates (foxglove-sdk).

One channel per wheel and message (`/node1/STATE`, `/node1/FUSED`, `/node2/TRAFFIC`, ...), JSON encoded, each
with a JSON schema: the protocol messages' schemas come from their definition (protocol/messages.toml
via the generated `FIELDS`, units in the descriptions), the estimation records' from `ESTIMATE_SCHEMAS`.
Log time = the host's receive time. The same channels go to the MCAP file (`run.mcap` beside
messages.jsonl, opens in Foxglove) and, with a port, to a WebSocket server (`--foxglove PORT`).

A full disk: the SDK does not raise on a failed write (it prints and then refuses every later one), so
the recorder checks the free space of the MCAP's file system once a second and, below `min_free_bytes`,
closes the MCAP file while it can still write its footer (what was recorded stays readable), says so
once, and goes on without it; the JSON-lines log and the daemon are not affected.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

from host.daemon.stages import Stage

log = logging.getLogger(__name__)

_NUM = {"f32": "number", "u8": "integer", "u16": "integer", "u32": "integer", "u64": "integer", "i8": "integer",
        "i16": "integer", "i32": "integer"}
_COMMON = {"node": {"type": ["integer", "null"], "description": "wheel node id"},
           "mcu_time_us": {"type": "integer", "description": "MCU time, unwrapped, us"}}


def _n(desc: str, nullable: bool = False) -> dict:
    return {"type": ["number", "null"] if nullable else "number", "description": desc}


ESTIMATE_SCHEMAS: dict[str, dict] = {
    "FUSED": {"sinkage_mm": _n("fused sinkage, mm"), "sinkage_var_mm2": _n("its variance, mm^2"),
              "ir_error_mm": _n("estimated IR error b + dx*s + dy*c, mm"), "terrain_pitch_deg": _n("slope state, deg"),
              "ir_bias_mm": _n("IR bias state b, mm"), "terrain_roll_deg": _n("cross-slope state, deg"),
              "ir_used": {"type": "boolean"}, "ir_reject": {"type": ["string", "null"]},
              "vision_age_s": _n("since the newest vision capture applied, s", True),
              "vision_stale": {"type": "boolean"},
              "vision_rejected_gate": {"type": "integer", "description": "vision results the innovation gate left out"},
              "latency_ms": _n("frame read -> this estimate, ms", True)},
    "FUSED_CYCLE": {"cycle": {"type": "integer"}, "midstance_time_us": {"type": "integer"},
                    "sinkage_mm": _n("fused midstance sinkage, mm"), "sinkage_var_mm2": _n("variance, mm^2"),
                    "ir_midstance_mm": _n("the MCU's IR midstance sinkage, mm", True), "leg_index": {"type": "integer"},
                    "vision_updates": {"type": "integer"}, "flags": {"type": "integer"}},
    "TRAFFIC": {"cycle": {"type": "integer"}, "midstance_time_us": {"type": ["integer", "null"]},
                "sinkage_mm": _n("midstance sinkage, mm"),
                "class": {"type": "string", "enum": ["GO", "MAYBE", "NO-GO"]},
                "sinkage_class": {"type": "string"}, "eta_d": _n("predicted tractive efficiency"),
                "eta_sd": _n("its standard deviation"), "eta_model": {"type": "string"},
                "eta_source": {"type": "string"}, "in_valid_band": {"type": "boolean"},
                "slip": _n("measured slip", True), "slip_flagged": {"type": "boolean"}, "foot": {"type": "string"},
                "previous_foot": {"type": "string"}, "leg_index": {"type": "integer"}},
}


def protocol_schema(msg_cls) -> dict:
    props = dict(_COMMON)
    for name, typ, count, unit in msg_cls.FIELDS:
        item = {"type": _NUM.get(typ, "number")}
        props[name] = ({"type": "array", "items": item, "minItems": count, "maxItems": count}
                       if count > 1 else item) | {"description": f"{typ}, {unit}"}
    return {"title": msg_cls.NAME, "type": "object", "properties": props}


def estimate_schema(name: str) -> dict:
    return {"title": name, "type": "object", "properties": {**_COMMON, **ESTIMATE_SCHEMAS[name]}}


class FoxgloveRecorder:
    MIN_FREE_BYTES = 8 << 20
    DISK_CHECK_S = 1.0

    def __init__(self, mcap_path: Path | None = None, ws_port: int | None = None, ws_host: str = "127.0.0.1",
                 min_free_bytes: int = MIN_FREE_BYTES):
        import foxglove

        self.min_free_bytes = min_free_bytes
        self._next_disk_check = 0.0
        self.mcap_closed_reason: str | None = None
        self._fg = foxglove
        self.ctx = foxglove.Context()
        self.mcap_path = Path(mcap_path) if mcap_path else None
        self._writer = None
        self.server = None
        if self.mcap_path is not None:
            self.mcap_path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = foxglove.open_mcap(str(self.mcap_path), allow_overwrite=True, context=self.ctx)
        self._port: int | None = None
        if ws_port is not None:
            self.server = foxglove.start_server(name="wheelsink", host=ws_host, port=ws_port, context=self.ctx)
            self._port = self.server.port
        self._channels: dict[str, object] = {}
        self.messages = 0
        self.errors = 0
        self.last_error: str | None = None

    @property
    def port(self) -> int | None:
        """The WebSocket port (kept after the server stopped, for the stats)."""
        return self._port

    def _channel(self, topic: str, schema_fn):
        ch = self._channels.get(topic)
        if ch is None:  # the schema is built once, with the channel
            ch = self._fg.Channel(topic, schema=schema_fn(), context=self.ctx)
            self._channels[topic] = ch
        return ch

    def _check_disk(self) -> None:
        now = time.monotonic()
        if self._writer is None or now < self._next_disk_check:
            return
        self._next_disk_check = now + self.DISK_CHECK_S
        try:
            st = os.statvfs(self.mcap_path.parent)
            free = st.f_bavail * st.f_frsize
        except OSError as e:
            free, why = 0, f"cannot check the disk: {e.strerror}"
        else:
            why = f"disk nearly full ({free >> 20} MiB free < {self.min_free_bytes >> 20} MiB)"
        if free < self.min_free_bytes:
            self.mcap_closed_reason = why
            log.error("MCAP %s: %s: closed (readable up to now); JSON lines continue", self.mcap_path, why)
            self._close_writer()

    def _log(self, topic: str, schema_fn, rec: dict) -> None:
        self._check_disk()
        try:
            self._channel(topic, schema_fn).log(rec, log_time=time.time_ns())
            self.messages += 1
        except Exception as e:  # a full disk or a closed sink: count it, keep the daemon and the JSON lines going
            self.errors += 1
            if self.last_error is None:
                log.error("foxglove/MCAP output: %s (JSON lines continue; further errors counted)", e)
            self.last_error = str(e)

    def message(self, node: int | None, msg, rec: dict) -> None:
        """A decoded protocol message (its record as the JSON-lines log has it)."""
        self._log(f"/node{node if node is not None else 0}/{msg.NAME}", lambda: protocol_schema(type(msg)),
                  {k: rec.get(k) for k in ("node", "mcu_time_us", *(f[0] for f in msg.FIELDS))})

    def estimate(self, rec: dict) -> None:
        name = rec.get("msg")
        if name not in ESTIMATE_SCHEMAS:
            return
        body = {k: v for k, v in rec.items() if k != "msg"}
        self._log(f"/node{rec.get('node') or 0}/{name}", lambda: estimate_schema(name), body)

    def stats(self) -> dict:
        return {"mcap": None if self.mcap_path is None else str(self.mcap_path), "port": self.port,
                "mcap_closed_reason": self.mcap_closed_reason,
                "messages": self.messages, "errors": self.errors, "last_error": self.last_error,
                "channels": sorted(self._channels)}

    def _close_writer(self) -> None:
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception as e:
                self.errors += 1
                self.last_error = str(e)
                log.error("MCAP close: %s", e)
            self._writer = None

    def close(self) -> None:
        self._close_writer()
        if self.server is not None:
            self.server.stop()
            self.server = None


class RecorderStage(Stage):
    """The daemon stage: every decoded message of the daemon, and its estimates, go to the recorder."""

    name = "foxglove"

    def __init__(self, recorder: FoxgloveRecorder):
        self.recorder = recorder

    def attach(self, daemon) -> None:
        from host.record.jsonl import json_safe

        daemon.recorder = self.recorder
        est = getattr(daemon, "estimation", None)
        if est is not None:  # the estimation stages were attached first: tee their records
            prev = est.emit

            def emit(rec: dict) -> None:
                prev(rec)
                self.recorder.estimate({k: json_safe(v) for k, v in rec.items()})

            est.emit = emit

    def on_message(self, link, frame) -> None:
        from host.record.jsonl import json_safe

        msg = frame.msg
        rec = {"node": link.node_id, "mcu_time_us": link.last_mcu_time_us}
        rec.update({k: json_safe(v) for k, v in msg.to_dict().items()})
        self.recorder.message(link.node_id, msg, rec)

    def close(self) -> None:
        self.recorder.close()

    def stats(self) -> dict:
        return self.recorder.stats()


def attach_recorder(daemon, recorder: FoxgloveRecorder) -> None:
    """Register the recorder as a daemon stage (after the estimation stages, whose records it tees)."""
    daemon.add_stage(RecorderStage(recorder))
