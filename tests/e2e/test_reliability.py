"""Regression tests for the reliability defects of issue 7 (items 2, 3, 5, 6, 7, 8), on the real path.

Black box: the daemon and the simulator run as `wheelsink` subprocesses; bytes reach them through a pty
(serial) or through the emulated SLCAN USB-CAN adapter (CAN); CAN frames come from the real posix
firmware. Expectations are independent of the code under test: the simulator's own counts, the
frames the firmware sent over its serial link, the generated DBC read by cantools, or counts the test
itself injected.
"""

from __future__ import annotations

import errno
import json
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import cantools
import pytest

from hil_sim.firmware import PosixFirmware
from hil_sim.link import PtyLink
from hil_sim.slcan import CanFrame, SlcanAdapter
from protocol.codec import StreamDecoder, encode_message
from protocol.generated.messages import HilSensor, State

from ..conftest import REPO

WHEELSINK = Path(sys.executable).with_name("wheelsink")
DBC = REPO / "protocol" / "generated" / "wheelsink.dbc"


# ------------------------------------------------------------------------------------------ helpers
def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(WHEELSINK), *args], capture_output=True, text=True, timeout=timeout)


def _wait(cond, timeout_s: float = 30.0, step_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step_s)
    return bool(cond())


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _lines(path: Path) -> list[str]:
    try:
        return path.read_text().splitlines()
    except OSError:
        return []


def _telemetry(path: Path) -> list[dict]:
    """The log's records of decoded frames (stages such as fusion add records of their own)."""
    out = []
    for x in _lines(path):
        try:
            r = json.loads(x)
        except ValueError:
            continue  # a line being written
        if "seq" in r:
            out.append(r)
    return out


class DaemonProc:
    """`wheelsink daemon ARGS --out OUT` as a subprocess, stopped with SIGTERM like a service manager."""

    def __init__(self, out: Path, *args: str, preexec_fn=None):
        self.out = out
        self.proc = subprocess.Popen(
            [str(WHEELSINK), "daemon", *args, "--out", str(out), "--quiet", "--time-sync-period", "0"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=preexec_fn)

    @property
    def stats_path(self) -> Path:
        return self.out / "daemon_stats.json"

    def stats(self) -> dict | None:
        return _read_json(self.stats_path)

    def log_stats(self) -> dict:
        """The messages.jsonl writer's counters in the latest daemon_stats.json ({} before the first)."""
        s = self.stats() or {}
        return s.get("stages", {}).get("messages.jsonl", {})

    def decoded(self) -> int:
        s = self.stats()
        return sum(w["decoder"]["decoded"] for w in s["wheels"].values()) if s and s.get("wheels") else 0

    def stop(self, timeout_s: float = 20.0) -> tuple[int, str, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, err = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        return self.proc.returncode, out, err

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.communicate()


def _state_frames(seqs, step0: int = 0) -> bytes:
    return b"".join(encode_message(State(step=step0 + s, roll_rad=0.01, pitch_rad=-0.02, leg_angle_rad=0.5,
                                         theta_w_rad=0.1, ir_distance_mm=90.0, ir_sinkage_mm=12.5,
                                         ir_adc=1500, encoder_raw=900, gyro_raw=(1, 2, 3),
                                         accel_raw=(0, 0, 2048), fault_flags=0, phase=1, leg_index=0),
                                   s & 0xFFFF, (step0 + s) * 20_000) for s in seqs)


def _firmware_run(posix_fw: Path, tmp_path: Path, node_id: int, steps: int):
    """Run the real posix firmware with a CAN controller: (messages it sent on serial, its CAN frames)."""
    serial_frames, can_frames = [], []
    dec = StreamDecoder()
    with PosixFirmware(posix_fw, node_id=node_id, can=True, config_store=tmp_path / f"n{node_id}.flash") as fw:
        for k in range(1, steps + 1):
            enc = (k * 7) % 3600
            sample = HilSensor(sample_time_us=k * 20_000, ir_adc=(1500, 1502, 1498, 1501), encoder_raw=enc,
                               gyro_raw=(0, 0, 16), accel_raw=(0, 0, 2048), flags=0)
            serial_frames += dec.feed(fw.step(sample))
            can_frames += fw.can_frames()
    return serial_frames, can_frames


def _send_can(adapter: SlcanAdapter, frames) -> None:
    for fid, data in frames:
        adapter.send(CanFrame(fid, bytes(data)))


# ---------------------------------------------------------------- item 5: every node id decodes on CAN
@pytest.mark.parametrize("node_id", [1, 15])
def test_can_node_decodes_with_the_dbc_alone_and_in_the_daemon(posix_fw, tmp_path, adapter, node_id):
    serial, can_frames = _firmware_run(posix_fw, tmp_path, node_id, steps=60)
    assert can_frames and all(fid & 0xF == node_id for fid, _ in can_frames)
    # Any CAN tool with the generated DBC alone: every frame the board sends is in the database.
    db = cantools.database.load_file(str(DBC))
    for fid, data in can_frames:
        db.get_message_by_frame_id(fid).decode(data)
    states_sent = sum(1 for f in serial if f.msg.NAME == "STATE")
    assert states_sent == 60

    d = DaemonProc(tmp_path / "out", "--can", f"slcan:{adapter.path}@500000")
    try:
        assert _wait(lambda: adapter.is_open), "daemon did not open the adapter"
        _send_can(adapter, can_frames)
        _wait(lambda: len(_telemetry(d.out / "messages.jsonl")) >= len(serial))
    finally:
        rc, _, err = d.stop()
    assert rc == 0, err
    wheels = d.stats()["wheels"]
    assert list(wheels) == [f"can0:node{node_id}"]
    w = wheels[f"can0:node{node_id}"]
    assert w["messages"]["STATE"] == states_sent
    assert w["decoder"]["lost_total"] == 0
    # What the daemon decoded from CAN is what the firmware sent on serial, field by field.
    logged = {(r["msg"], r["seq"]): r for r in _telemetry(d.out / "messages.jsonl")}
    for f in serial:
        if f.msg.NAME == "STATE":
            r = logged[("STATE", f.seq & 0xFF)]
            assert r["ir_adc"] == f.msg.ir_adc and r["step"] == f.msg.step and r["node"] == node_id


# ---------------------------------------------------------------- item 2: junk SLCAN lines
JUNK_LINES = (b"T1\r", b"\xff\r", b"T00001001FAA\r", b"t123AB\r", b"\xfe\xfd\x07", b"Tzzzzzzzz8\r")


def test_malformed_slcan_lines_are_counted_and_decoding_continues(posix_fw, tmp_path, adapter):
    serial, can_frames = _firmware_run(posix_fw, tmp_path, 1, steps=20)
    half = len(can_frames) // 2
    d = DaemonProc(tmp_path / "out", "--can", f"slcan:{adapter.path}@500000")
    try:
        assert _wait(lambda: adapter.is_open), "daemon did not open the adapter"
        # Cut on a sample boundary: the first frame of the second half starts a sample (part 0).
        while (can_frames[half][0] >> 4) & 0xFF:
            half += 1
        _send_can(adapter, can_frames[:half])
        for junk in JUNK_LINES:
            adapter.link.write(junk)
        _send_can(adapter, can_frames[half:])
        _wait(lambda: len(_telemetry(d.out / "messages.jsonl")) >= len(serial))
    finally:
        rc, _, err = d.stop()
    assert rc == 0, err
    stats = d.stats()
    w = stats["wheels"]["can0:node1"]
    assert w["decoder"]["decoded"] == len(serial), "frames after the junk must decode"
    assert w["decoder"]["lost_total"] == 0
    bus = stats["sources"]["can0"]
    assert bus["backend_errors"]["total"] == len(JUNK_LINES)


# ---------------------------------------------------------------- item 7: CAN loss counted as what it is
def test_can_loss_counted_per_cause_and_node(posix_fw, tmp_path, adapter):
    serial, can_frames = _firmware_run(posix_fw, tmp_path, 2, steps=30)
    samples: list[list[tuple[int, bytes]]] = []  # frames grouped by sample (part 0 starts one)
    for fid, data in can_frames:
        if (fid >> 4) & 0xFF == 0:
            samples.append([])
        samples[-1].append((fid, data))
    assert len(samples) == len(serial)
    lost_sample = 12
    assert len(samples[lost_sample]) > 2
    wire: list[tuple[int, bytes, bool, bool]] = []  # (id, data, extended, remote)
    impersonating = standard = remote = unknown = 0
    for i, parts in enumerate(samples):
        for j, (fid, data) in enumerate(parts):
            if i == lost_sample and j == 1:
                continue  # one part lost on the bus: exactly one sample lost
            wire.append((fid, data, True, False))
            if i % 4 == 1 and j == 1:
                # A frame with this node's id and part but another sample's sequence byte and junk data.
                wire.append((fid, bytes([(data[0] - 40) & 0xFF]) + b"\x55" * (len(data) - 1), True, False))
                impersonating += 1
        if i % 5 == 2:
            wire.append((0x123, b"\x01\x02", False, False))
            standard += 1
            wire.append(((parts[0][0]), b"", True, True))
            remote += 1
            wire.append((0x1FFFF001, b"\x00" * 8, True, False))  # an id no node uses, node nibble 1
            unknown += 1
    d = DaemonProc(tmp_path / "out", "--can", f"slcan:{adapter.path}@500000")
    try:
        assert _wait(lambda: adapter.is_open), "daemon did not open the adapter"
        for fid, data, ext, rtr in wire:
            adapter.send(CanFrame(fid, data, ext, rtr))
        _wait(lambda: len(_telemetry(d.out / "messages.jsonl")) >= len(serial) - 1)
    finally:
        rc, _, err = d.stop()
    assert rc == 0, err
    stats = d.stats()
    assert list(stats["wheels"]) == ["can0:node2"], "junk frames created wheels"
    dec = stats["wheels"]["can0:node2"]["decoder"]
    assert dec["decoded"] == len(serial) - 1
    assert dec["lost_by_cause"]["can_incomplete"] == 1
    assert dec["lost_total"] == 1
    assert dec["foreign_frames"] == impersonating
    no_node = stats["sources"]["can0"]["no_node"]
    assert no_node["standard"] == standard and no_node["remote"] == remote and no_node["unknown_id"] == unknown


# ---------------------------------------------------------------- item 6: unplug and reset accounting
def _run_and_score(tmp_path: Path, name: str, *args: str) -> tuple[dict, dict, dict]:
    out = tmp_path / name
    r = _cli("run", "--scenario", "flat", "--out", str(out), *args)
    assert r.returncode == 0, r.stderr
    s = _cli("score", str(out))
    assert s.returncode == 0, s.stderr
    return json.loads(s.stdout)["frames"], _read_json(out / "daemon_stats.json"), _read_json(out / "sim_summary.json")


def test_unplug_and_reset_losses_are_accounted(posix_fw, tmp_path):
    # The repro is --duration 30 with unplug@5+2, reset@12, unplug@20+0.1; the same, shorter.
    fr, stats, summary = _run_and_score(tmp_path, "r", "--duration", "8", "--fault", "unplug@2+1.5",
                                        "--fault", "reset@4.5", "--fault", "unplug@6+0.1")
    assert summary["fault_counts"] == {"unplug": 2, "replug": 2, "reset": 1}
    assert fr["expected"] == summary["nodes"]["1"]["frames_sent"]
    missing = fr["expected"] - fr["decoded"]
    assert missing > 70  # 1.6 s unplugged at 51 frames/s
    assert fr["lost_by_cause"]["unplugged"] == missing  # the link has no other fault
    assert fr["lost_total"] == missing
    assert fr["accounted"] is True
    (w,) = stats["wheels"].values()
    assert w["decoder"]["seq_resets"] == 1


def test_reset_hidden_in_an_unplug_is_reported(posix_fw, tmp_path):
    fr, stats, _ = _run_and_score(tmp_path, "h", "--duration", "6", "--fault", "unplug@2+2", "--fault", "reset@3")
    (w,) = stats["wheels"].values()
    assert w["decoder"]["resets_during_unplug"] == 1
    # Frames of the new boot before the replug are known from its sequence numbers / STATUS ...
    assert fr["lost_by_cause"]["unplugged"] >= 40
    # ... those sent between the unplug and the reset are not: the score says the sum does not close.
    assert fr["decoded"] + fr["lost_total"] < fr["expected"]
    assert fr["accounted"] is False


# ---------------------------------------------------------------- item 3: disk full, EFBIG, kill -9
def _feeder(port: PtyLink):
    """Write `n` STATE frames into the pty, continuing the sequence across calls."""
    seq = [0]

    def feed(n: int) -> None:
        port.write(_state_frames(range(seq[0], seq[0] + n)))
        seq[0] += n
    return feed, seq


def _stats_decoded_at_least(d: DaemonProc, n: int):
    return lambda: d.decoded() >= n


def _check_log_accounting(d: DaemonProc, sent: int, err: str, reason: str) -> dict:
    stats = d.stats()
    (w,) = stats["wheels"].values()
    assert w["decoder"]["decoded"] == sent and w["decoder"]["lost_total"] == 0
    lines = _lines(d.out / "messages.jsonl")
    recs = [json.loads(x) for x in lines]  # a torn line fails here
    log = stats["stages"]["messages.jsonl"]
    assert log["records_written"] == len(lines)
    assert log["records_written"] + log["records_dropped"] == log["records"]
    assert sum(1 for r in recs if "seq" in r) <= sent <= log["records"]
    errors = [x for x in err.splitlines() if reason in x and "messages.jsonl" in x]
    assert len(errors) == 1, err  # one line for the log; other writers (estimates, stats) say theirs once each
    assert "Traceback" not in err
    return stats


def test_log_file_size_limit_pauses_logging_and_keeps_reading(tmp_path):
    """EFBIG (RLIMIT_FSIZE): logging stops with one error line; the wheel is still read; stats written."""
    limit = 96 * 1024

    def limit_fsize():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    port = PtyLink()
    feed, seq = _feeder(port)
    d = DaemonProc(tmp_path / "out", "--serial", port.path, preexec_fn=limit_fsize)
    try:
        assert port.wait_for_reader(30)
        for _ in range(4):  # ~500 bytes of JSON per record: well past the limit
            feed(150)
            assert _wait(_stats_decoded_at_least(d, seq[0])), "the wheel is no longer read"
    finally:
        rc, _, err = d.stop()
        port.close()
    assert rc == 0, err
    stats = _check_log_accounting(d, seq[0], err, "File too large")
    assert stats["stages"]["messages.jsonl"]["records_dropped"] > 0
    assert (d.out / "messages.jsonl").stat().st_size <= limit


@pytest.fixture
def tiny_disk(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    # 1 MiB: the space freed after the fill must hold both logs' backlogs (messages + estimates, ~200 KB in
    # the test), or the resumed writers fill the disk again within the second between two stats files
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {r.stderr.decode().strip()}")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def _fill(mnt: Path) -> Path:
    filler = mnt / "filler"
    with open(filler, "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
        except OSError as e:
            assert e.errno == errno.ENOSPC
    return filler


def test_disk_full_pauses_logging_resumes_and_keeps_stats(tmp_path, tiny_disk):
    port = PtyLink()
    feed, seq = _feeder(port)
    d = DaemonProc(tiny_disk / "run", "--serial", port.path)
    try:
        assert port.wait_for_reader(30)
        feed(100)
        assert _wait(lambda: len(_telemetry(d.out / "messages.jsonl")) >= 100)
        assert _wait(_stats_decoded_at_least(d, 100))
        filler = _fill(tiny_disk)
        for _ in range(4):
            feed(50)
            assert _wait(_stats_decoded_at_least(d, seq[0])), "stats not written or the wheel not read"
        assert _wait(lambda: d.log_stats().get("paused") is True)
        full_lines = len(_lines(d.out / "messages.jsonl"))
        filler.unlink()  # space comes back
        feed(50)
        assert _wait(lambda: d.log_stats().get("paused") is False), "logging did not resume"
        assert _wait(lambda: len(_lines(d.out / "messages.jsonl")) > full_lines)
    finally:
        rc, _, err = d.stop()
        port.close()
    assert rc == 0, err
    _check_log_accounting(d, seq[0], err, "No space left on device")


def test_kill_9_keeps_the_accounting_of_the_last_period(tmp_path):
    port = PtyLink()
    feed, seq = _feeder(port)
    d = DaemonProc(tmp_path / "killed", "--serial", port.path)
    try:
        assert port.wait_for_reader(30)
        feed(100)
        assert _wait(_stats_decoded_at_least(d, 100)), "no periodic daemon_stats.json"
        feed(100)
        assert _wait(_stats_decoded_at_least(d, 200)), "daemon_stats.json not rewritten"
    finally:
        d.kill()
    killed = d.stats()
    assert killed is not None, "daemon_stats.json missing or torn after kill -9"
    assert not list(d.out.glob("daemon_stats.json.*")), "temporary file left visible"
    # Same schema as the file written on a clean exit.
    clean = DaemonProc(tmp_path / "clean", "--serial", port.path, "--duration", "1")
    try:
        assert port.wait_for_reader(30)
        feed(10)
    finally:
        rc, _, err = clean.stop()
        port.close()
    assert rc == 0, err

    final = clean.stats()
    assert killed["final"] is False and final["final"] is True
    assert set(killed) == set(final)
    wk, wf = next(iter(killed["wheels"].values())), next(iter(final["wheels"].values()))
    assert set(wk) == set(wf) and set(wk["decoder"]) == set(wf["decoder"])
    assert set(killed["stages"]) == set(final["stages"])
    assert wk["decoder"]["decoded"] >= 200


# ---------------------------------------------------------------- item 8: numeric arguments
BAD_ARGS = [
    ("run", "--duration", "inf"), ("run", "--duration", "nan"), ("run", "--duration", "1e7"),
    ("run", "--duration", "-1"), ("run", "--seed", "-1"), ("run", "--seed", str(2**64)),
    ("run", "--mcu-clock-start-us", "-5"), ("run", "--mcu-clock-start-us", str(2**32)),
    ("run", "--corrupt-rate", "nan"), ("run", "--byte-drop-rate", "inf"),
    ("hil", "--duration", "-1"), ("hil", "--duration", "inf"), ("hil", "--seed", "-3"),
    ("daemon", "--duration", "inf"), ("daemon", "--status-interval", "nan"),
    ("daemon", "--time-sync-period", "-1"), ("daemon", "--time-sync-period", "inf"), ("daemon", "--baud", "0"),
    ("demo", "--duration", "inf"), ("demo", "--duration", "-2"), ("demo", "--seed", "-1"),
]


@pytest.mark.parametrize("args", BAD_ARGS, ids=lambda a: " ".join(a))
def test_numeric_arguments_refused_with_one_line(tmp_path, args):
    cmd, *rest = args
    extra = {"run": ["--out", str(tmp_path / "o")], "hil": ["--no-wait"], "daemon": ["--serial", "/nonexistent"],
             "demo": ["--out", str(tmp_path / "o"), "--no-live"]}[cmd]
    r = _cli(cmd, *extra, *rest, timeout=30)
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert lines and rest[0] in lines[-1] and lines[-1].startswith("wheelsink"), r.stderr  # the one-line reason


def test_duration_longer_than_the_scenario_is_valid(posix_fw, tmp_path):
    scenario = tmp_path / "short.toml"
    text = (REPO / "hil_sim" / "scenarios" / "flat.toml").read_text()
    scenario.write_text(text.replace("duration_s = 60", "duration_s = 2"))
    out = tmp_path / "long"
    r = _cli("run", "--scenario", str(scenario), "--out", str(out), "--duration", "3")
    assert r.returncode == 0, r.stderr
    assert _read_json(out / "sim_summary.json")["steps"] == 150


def test_positive_time_limits_are_not_a_hang():
    """`daemon --duration inf` used to be accepted and run forever; the refusal must be immediate."""
    r = _cli("daemon", "--serial", "/nonexistent", "--duration", "inf", "--quiet", timeout=30)
    assert r.returncode == 2
