"""Outputs of issue 10: MCAP beside the JSON lines (read back with the independent `mcap` reader), the live
Foxglove server, a full disk, and `wheelsink report` PNGs."""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path

import pytest

RUN = """
name = "outputs"
duration_s = 8
[rover]
mcus = 2
[[section]]
name = "SSC-3"
length_m = 1.0
soil = "SSC-3"
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    from tests.conftest import run_scenario_text

    return run_scenario_text(tmp_path_factory.mktemp("outputs"), RUN, 8.0, foxglove_port=0)


def _jsonl(p: Path) -> list[dict]:
    return [json.loads(x) for x in p.read_text().splitlines() if x.strip()]


def test_mcap_has_every_message_with_a_schema(run_dir):
    from mcap.reader import make_reader

    with open(run_dir / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = Counter()
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "jsonschema" and channel.message_encoding == "json"
            body = json.loads(message.data)
            assert json.loads(schema.data)["title"] == channel.topic.rsplit("/", 1)[1]
            assert "mcu_time_us" in body
            counts[channel.topic] += 1
    want = Counter(f"/node{m['node']}/{m['msg']}" for m in _jsonl(run_dir / "messages.jsonl"))
    want += Counter(f"/node{m['node']}/{m['msg']}" for m in _jsonl(run_dir / "estimates.jsonl"))
    assert counts == want
    assert {"/node1/STATE", "/node2/FUSED", "/node1/TRAFFIC"} <= set(counts)
    assert {s.name for s in summary.schemas.values()} == {t.rsplit("/", 1)[1] for t in counts}  # one per message
    stats = json.loads((run_dir / "daemon_stats.json").read_text())["stages"]["foxglove"]
    assert stats["errors"] == 0 and stats["port"] and stats["messages"] == sum(want.values())


def test_a_full_disk_closes_the_mcap_and_keeps_it_readable(tmp_path):
    from mcap.reader import make_reader

    from host.record.foxglove_out import FoxgloveRecorder
    from protocol.generated.messages import State

    rec = FoxgloveRecorder(tmp_path / "a.mcap")
    for k in range(50):
        rec.message(1, State(step=k), {"node": 1, "mcu_time_us": k * 20_000, "step": k})
    rec.min_free_bytes = 1 << 62  # the file system now looks full
    rec._next_disk_check = 0.0
    for k in range(50, 100):
        rec.message(1, State(step=k), {"node": 1, "mcu_time_us": k * 20_000, "step": k})
    assert rec.stats()["mcap_closed_reason"].startswith("disk nearly full")
    rec.close()
    with open(tmp_path / "a.mcap", "rb") as f:
        steps = [json.loads(m.data)["step"] for _, _, m in make_reader(f).iter_messages()]
    assert steps == list(range(50))


def test_foxglove_server_serves_the_channels_live():
    """A WebSocket client (websocket-client, not the SDK) speaking Foxglove's protocol sees the channel
    advertised with its schema, subscribes, and receives the message as logged."""
    import struct

    import websocket

    from host.record.foxglove_out import FoxgloveRecorder
    from protocol.generated.messages import State

    rec = FoxgloveRecorder(None, ws_port=0)
    try:
        rec.message(1, State(step=1), {"node": 1, "mcu_time_us": 20_000, "step": 1})
        ws = websocket.create_connection(f"ws://127.0.0.1:{rec.port}", timeout=5,
                                         subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"])
        try:
            channels = []
            for _ in range(10):
                op = json.loads(ws.recv())
                if op.get("op") == "advertise":
                    channels = op["channels"]
                    break
            (ch,) = [c for c in channels if c["topic"] == "/node1/STATE"]
            assert json.loads(ch["schema"])["title"] == "STATE" and ch["encoding"] == "json"
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": ch["id"]}]}))
            deadline = time.monotonic() + 5
            data = b""
            while not data and time.monotonic() < deadline:
                rec.message(1, State(step=42), {"node": 1, "mcu_time_us": 840_000, "step": 42})
                ws.settimeout(0.5)
                try:
                    m = ws.recv()
                except websocket.WebSocketTimeoutException:
                    continue
                if isinstance(m, bytes):
                    data = m
            opcode, sub_id, _log_time_ns = struct.unpack_from("<BIQ", data)
            body = json.loads(data[13:])
            assert (opcode, sub_id) == (1, 7) and body["step"] == 42 and body["mcu_time_us"] == 840_000
        finally:
            ws.close()
    finally:
        rec.close()


def test_report_writes_the_four_plots(run_dir, tmp_path):
    from host.cli import main

    assert main(["report", str(run_dir), "--out", str(tmp_path / "rep")]) == 0
    names = sorted(p.name for p in (tmp_path / "rep").iterdir())
    assert names == ["midstance_per_soil.png", "sinkage_time.png", "stance_phase.png", "traverse_class.png"]
    for n in names:
        assert (tmp_path / "rep" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["report", str(tmp_path / "nothing")]) == 2
