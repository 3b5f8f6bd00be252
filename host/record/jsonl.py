"""JSON-lines recorder: one compact JSON object per line, buffered, flushed at least every interval.

Used for the daemon's `messages.jsonl` and the camera workers' logs. A crash costs at most the last
`flush_interval_s` of records and a torn last line (readers skip it).

A full disk (ENOSPC), a file-size limit (EFBIG) or any other write error never raises: the file is cut
back to its last complete line, one error line is logged, logging pauses and records wait in a bounded
backlog (`BACKLOG_MAX_BYTES`; beyond it they are dropped and counted). Every `RETRY_S` the backlog is
tried again; when the write goes through, logging resumes (one warning line). `stats()` says how many
records reached the file, how many were dropped, and whether logging is paused.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

from host.daemon.stages import Stage

if TYPE_CHECKING:
    from host.daemon.core import WheelLink
    from protocol.codec import Frame

log = logging.getLogger(__name__)
RETRY_S = 1.0
BACKLOG_MAX_BYTES = 1 << 20
FLUSH_BYTES = 1 << 16  # write at least this often too


def json_safe(v):
    """A value JSON can hold: NaN / inf -> None (null means "not available"), tuples -> lists."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, tuple):
        return [json_safe(x) for x in v]
    return v


class JsonlLog:
    def __init__(self, path: Path, flush_interval_s: float = 0.5):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._fd: int | None = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC, 0o644)
        self._size = os.fstat(self._fd).st_size  # bytes on disk, always ending on a complete line
        self._buf = bytearray()
        if self._size and os.pread(self._fd, 1, self._size - 1) != b"\n":
            try:  # a torn last line from an earlier crash: start ours on a fresh line
                self._size += os.write(self._fd, b"\n")
            except OSError:
                pass
        self._interval = flush_interval_s
        self._next_flush = time.monotonic() + flush_interval_s
        self._next_retry = 0.0
        self.records = 0  # records handed to write()
        self.records_written = 0  # complete lines in the file
        self.records_dropped = 0  # lost to a full disk (backlog full, or still waiting at close)
        self.paused = False
        self.last_error: str | None = None

    def write(self, record: dict) -> None:
        self.records += 1
        line = (json.dumps(record, separators=(",", ":")) + "\n").encode()
        if self.paused and len(self._buf) + len(line) > BACKLOG_MAX_BYTES:
            self.records_dropped += 1
            return
        self._buf += line
        now = time.monotonic()
        if now >= self._next_flush or len(self._buf) >= FLUSH_BYTES:
            self.flush(now)
            self._next_flush = now + self._interval

    def tick(self, now: float | None = None) -> None:
        """Flush when the interval is up, also when no record has come since (call it regularly)."""
        now = time.monotonic() if now is None else now
        if self._buf and now >= self._next_flush:
            self.flush(now)
            self._next_flush = now + self._interval

    def flush(self, now: float | None = None) -> bool:
        """Write the backlog; False while logging is paused (a write failed and the retry is not due)."""
        if self._fd is None or not self._buf:
            return not self.paused
        now = time.monotonic() if now is None else now
        if self.paused and now < self._next_retry:
            return False
        view, done = memoryview(self._buf), 0
        try:
            while done < len(view):
                done += os.write(self._fd, view[done:])
        except OSError as e:
            view.release()
            self._failed(e, done, now)
            return False
        view.release()
        self.records_written += self._buf.count(b"\n")
        self._size += done
        self._buf.clear()
        if self.paused:
            self.paused = False
            log.warning("%s: logging resumed (%d records dropped while it was paused)", self.path,
                        self.records_dropped)
        return True

    def _failed(self, e: OSError, done: int, now: float) -> None:
        # Keep whole lines only: what reached the file past the last complete line is cut off again
        # and stays in the backlog.
        whole = self._buf.rfind(b"\n", 0, done) + 1
        if whole < done:
            try:
                os.ftruncate(self._fd, self._size + whole)
            except OSError:
                pass
        self.records_written += self._buf.count(b"\n", 0, whole)
        self._size += whole
        del self._buf[:whole]
        self._next_retry = now + RETRY_S
        self.last_error = os.strerror(e.errno) if e.errno else str(e)
        if not self.paused:
            self.paused = True
            log.error("%s: %s: logging paused, the wheels are still read (retry every %.0f s)",
                      self.path, self.last_error, RETRY_S)

    def stats(self) -> dict:
        return {"path": str(self.path), "records_written": self.records_written,
                "records_dropped": self.records_dropped, "backlog_bytes": len(self._buf), "paused": self.paused,
                "last_error": self.last_error}

    def close(self) -> None:
        if self._fd is None:
            return
        self._next_retry = 0.0
        self.flush()
        if self._buf:  # the disk is still full: what is left is lost, and counted
            self.records_dropped += self._buf.count(b"\n")
            self._buf.clear()
        os.close(self._fd)
        self._fd = None


class MessageLog(Stage):
    """The daemon's `messages.jsonl`: one record per decoded message (wheel, node, host and MCU time,
    sequence number, message name and its fields; NaN / inf as null)."""

    name = "messages.jsonl"

    def __init__(self, path: Path, flush_interval_s: float = 0.5):
        self.log = JsonlLog(path, flush_interval_s)

    def on_message(self, link: WheelLink, frame: Frame) -> None:
        msg = frame.msg
        rec = {"wheel": link.name, "node": link.node_id, "host_time_s": round(time.time(), 6),
               "mcu_time_us": link.last_mcu_time_us, "seq": frame.seq, "msg": msg.NAME}
        for k, v in msg.to_dict().items():
            rec[k] = json_safe(v)
        self.log.write(rec)

    def tick(self, now_s: float) -> None:
        self.log.tick(now_s)

    def close(self) -> None:
        self.log.close()

    def stats(self) -> dict:
        return {"records": self.log.records, **self.log.stats()}


def read_jsonl(path: Path) -> list[dict]:
    """The records of a JSON-lines file ([] if there is none); a line that does not parse (a torn last line)
    or is not an object costs that line only."""
    out = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict):
                out.append(rec)
    return out
