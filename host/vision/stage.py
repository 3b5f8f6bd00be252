"""The daemon's vision stage: one per camera, at the camera's rate, never on the telemetry thread.

Each stage subscribes to a camera worker (`CameraWorker.listeners`) and measures every frame with the
camera's calibration (wheel-leg, rimmed or ToF). Two modes:

- real time: the listener only leaves the frame in a one-frame mailbox; the stage's own thread takes
  the newest one. A frame replaced before it was taken is dropped and counted (`dropped`): a slow
  pipeline never slows the camera, let alone the telemetry.
- lockstep (`wheelsink run`): every frame is measured in order, on the camera's thread, so a run is
  deterministic; the simulation waits for the camera (its feed has a bounded queue).

Each result is one record (host/vision/README.md): node, `capture_time_us` on that node's MCU time base
(real cameras through the daemon's clock map, host time -> MCU time; the simulated camera is stamped
with the MCU time of its capture directly), `sinkage_mm` or null with `reason`, `quality`, `method`.
The body pitch for Eq. 5 is the node's STATE pitch nearest to the capture time.

A measurement that raises is logged, counted (`errors`) and the stage goes on with a fresh measurer
(`restarts`); a camera whose worker thread died (device gone) is restarted from the daemon loop
(`VisionStages.tick` -> `supervise()`, with a back-off). Neither stops the daemon.
"""

from __future__ import annotations

import bisect
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from host.daemon.stages import Stage
from host.vision import result as R

log = logging.getLogger(__name__)

Measurer = Callable[[Any, float], R.VisionResult]  # (captured frame, pitch_rad) -> result


class PitchHistory:
    """(MCU time, pitch) of a node's STATE frames, for the pitch at a frame's capture time. Thread-safe."""

    def __init__(self, keep: int = 600):
        self._t: deque[int] = deque(maxlen=keep)
        self._p: deque[float] = deque(maxlen=keep)
        self._cv = threading.Condition()
        self._stalled = False  # a wait expired and no telemetry came since: do not wait again until it does
        self.wait_timeouts = 0

    def add(self, t_us: int, pitch_rad: float) -> None:
        with self._cv:
            if self._t and t_us < self._t[-1]:  # the MCU restarted: its clock too
                self._t.clear()
                self._p.clear()
            self._t.append(int(t_us))
            self._p.append(float(pitch_rad))
            self._stalled = False
            self._cv.notify_all()

    def at(self, t_us: int | None, wait_s: float = 0.0) -> float | None:
        """Pitch of the STATE nearest to t_us; waits up to wait_s for telemetry past t_us (lockstep).

        The wait includes a node that has sent nothing yet: a run's first frame is often measured before the
        first STATE is read, and taking no pitch then (or the pitch whenever it happens to come) made same-seed
        lockstep runs differ. A wait that expires is counted, and the next ones are skipped until telemetry comes
        (a camera whose wheel is silent costs one wait, not one per frame)."""
        with self._cv:
            if t_us is not None and wait_s > 0 and not self._stalled:
                end = time.monotonic() + wait_s
                while (not self._t or self._t[-1] < t_us) and time.monotonic() < end:
                    self._cv.wait(max(0.0, end - time.monotonic()))
                if not self._t or self._t[-1] < t_us:
                    self.wait_timeouts += 1
                    self._stalled = True
            if not self._t:
                return None
            if t_us is None:
                return self._p[-1]
            ts = list(self._t)
            i = bisect.bisect_left(ts, t_us)
            cand = [j for j in (i - 1, i) if 0 <= j < len(ts)]
            j = min(cand, key=lambda k: abs(ts[k] - t_us))
            return self._p[j]


class VisionProgress:
    """Per node, the latest capture time (MCU us) whose result has been emitted, refusals included (lockstep:
    the fusion waits on it so that it applies exactly the results captured up to its own time - D). Thread-safe."""

    def __init__(self) -> None:
        self._mark: dict[int, int] = {}
        self._cv = threading.Condition()

    def expect(self, node: int) -> None:
        """The node has a vision stage (nodes without one are never waited for)."""
        with self._cv:
            self._mark.setdefault(node, -1)

    def advance(self, node: int, t_us: int) -> None:
        with self._cv:
            self._mark[node] = max(self._mark.get(node, -1), int(t_us))
            self._cv.notify_all()

    def mark(self, node: int) -> int | None:
        with self._cv:
            return self._mark.get(node)

    def wait_past(self, node: int, t_us: int, timeout_s: float) -> bool:
        """Wait (wall clock, at most timeout_s) until the node's mark is >= t_us; False when it expired."""
        end = time.monotonic() + timeout_s
        with self._cv:
            if node not in self._mark:
                return True
            while self._mark[node] < t_us:
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(left)
            return True


class VisionStage:
    def __init__(self, name: str, node: int, make_measurer: Callable[[], Measurer],
                 stamp: Callable[[Any], int | None], emit: Callable[[dict], None], *, lockstep: bool,
                 pitch: PitchHistory | None = None, progress: VisionProgress | None = None):
        self.name = name
        self.progress = progress
        self.node = node
        self.make_measurer = make_measurer
        self.measurer = make_measurer()
        self.stamp = stamp
        self.emit = emit
        self.lockstep = lockstep
        self.pitch = pitch
        self.frames_in = 0
        self.processed = 0
        self.dropped = 0
        self.errors = 0
        self.restarts = 0
        self.last_error: str | None = None
        self._slot: Any = None
        self._cv = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ camera side (its thread)
    def on_frame(self, fr: Any) -> None:
        self.frames_in += 1
        if self.lockstep:
            self._process(fr)
            return
        with self._cv:
            if self._slot is not None:
                self.dropped += 1  # not taken before the next frame: the pipeline is behind
            self._slot = fr
            self._cv.notify()

    # ------------------------------------------------------------------ stage thread (real time)
    def start(self) -> None:
        if self.lockstep or self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name=f"vision {self.name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._slot is None and not self._stop:
                    self._cv.wait(0.5)
                if self._stop:
                    return
                fr, self._slot = self._slot, None
            self._process(fr)

    def stop(self, timeout_s: float = 5.0) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout_s)

    # ------------------------------------------------------------------ measuring
    def _process(self, fr: Any) -> None:
        t0 = time.perf_counter()
        try:
            t_us = self.stamp(fr)
        except Exception as e:  # a clock that cannot map this frame: still log the frame
            t_us = None
            log.warning("vision %s: capture time: %s", self.name, e)
        try:
            pitch = None
            if self.pitch is not None:
                pitch = self.pitch.at(t_us, wait_s=1.0 if self.lockstep else 0.0)
            res = self.measurer(fr, 0.0 if pitch is None else pitch)
        except Exception as e:  # a defect in a method must not stop the camera or the daemon
            self.errors += 1
            self.last_error = f"{type(e).__name__}: {e}"
            log.exception("vision %s: measurement failed; restarting the stage", self.name)
            res = R.VisionResult.refuse("?", R.INTERNAL, self.last_error)
            try:
                self.measurer = self.make_measurer()
                self.restarts += 1
            except Exception as e2:
                log.error("vision %s: cannot restart: %s", self.name, e2)
        self.processed += 1
        rec = {"node": self.node, "capture_time_us": t_us, **res.to_json(),
               "capture_time_s": round(float(getattr(fr, "capture_time_s", float("nan"))), 6),
               "process_ms": round(1e3 * (time.perf_counter() - t0), 3), "camera": self.name}
        try:
            self.emit(rec)
        except Exception as e:
            log.error("vision %s: cannot record a result: %s", self.name, e)
        if self.progress is not None and t_us is not None:
            self.progress.advance(self.node, t_us)  # after emit: every result up to t_us is with the fusion

    def stats(self) -> dict:
        return {"node": self.node, "frames_in": self.frames_in, "processed": self.processed,
                "dropped": self.dropped, "errors": self.errors, "restarts": self.restarts,
                "pitch_wait_timeouts": self.pitch.wait_timeouts if self.pitch is not None else 0,
                "last_error": self.last_error, "mode": "lockstep" if self.lockstep else "real time"}


def measurer_for(doc: dict[str, Any], where: str = "calibration") -> Callable[[], Measurer]:
    """A factory of frame measurers for a calibration document (validated now: a bad file fails here)."""
    kind = doc.get("kind")
    if kind == "wheelleg":
        from host.vision import wheelleg

        cal = wheelleg.WheelLegCalibration.from_json(doc, where)
        return lambda: (lambda fr, pitch: wheelleg.measure(fr.image, cal, pitch_rad=pitch))
    if kind == "rimmed":
        from host.vision import rimmed

        rcal = rimmed.RimmedCalibration.from_json(doc, where)
        return lambda: (lambda fr, pitch: rimmed.measure(fr.image, rcal))
    from host.vision import tof

    tcal = tof.ToFCalibration.from_json(doc, where)
    return lambda: (lambda fr, pitch: tof.measure(getattr(fr, "depth_mm", None), tcal))


def supervise(workers: list, backoff_s: float = 2.0) -> int:
    """Restart camera workers whose thread died with an error (a device that vanished); returns how many."""
    n = 0
    now = time.monotonic()
    for w in workers:
        th = getattr(w, "_thread", None)
        if th is None or th.is_alive() or w.ended:
            continue
        if now - getattr(w, "_vision_restart_at", 0.0) < backoff_s:
            continue
        w._vision_restart_at = now
        log.warning("camera %s stopped (%s): restarting it", w.name, w.error)
        w._stop.clear()
        w.reopens += 1
        w.start()
        n += 1
    return n


class VisionStages(Stage):
    """The daemon's vision stage (`daemon.add_stage(VisionStages(...))`), one VisionStage per camera.

    Register a camera with `add(camera_name, node, calibration, stamp)` (the calibration is validated
    there). Records go to `log_path` (JSON lines, `vision.jsonl`) and to the daemon's estimation
    pipeline (`on_vision`) when there is one; the body pitch comes from the wheel's STATE frames;
    `tick` restarts a camera worker whose thread died (a device that went away)."""

    name = "vision"

    def __init__(self, log_path: Any = None, lockstep: bool = False, restart_backoff_s: float = 2.0):
        from host.record.jsonl import JsonlLog
        from host.vision.threads import one_thread

        one_thread()  # every camera's vision on its own thread, each one thread of OpenCV / BLAS
        self.lockstep = lockstep
        self.restart_backoff_s = restart_backoff_s
        self.by_camera: dict[str, VisionStage] = {}
        self.pitch: dict[int, PitchHistory] = {}
        self.progress = VisionProgress()  # lockstep: the fusion waits on it (EstimationPipeline.lockstep_vision)
        self.camera_restarts = 0
        self._log = JsonlLog(log_path) if log_path else None
        self._lock = threading.Lock()
        self._daemon: Any = None
        self._next_check = 0.0

    # ------------------------------------------------------------------ Stage hooks
    def attach(self, daemon: Any) -> None:
        self._daemon = daemon

    def on_message(self, link: Any, frame: Any) -> None:
        if frame.msg.NAME == "STATE" and link.node_id is not None:
            h = self.pitch.get(link.node_id)
            if h is not None:
                h.add(link.last_mcu_time_us, frame.msg.pitch_rad)

    def on_frame(self, camera: str, frame: Any) -> None:
        st = self.by_camera.get(camera)
        if st is not None:
            st.on_frame(frame)

    def tick(self, now_s: float) -> None:
        if self.lockstep or now_s < self._next_check or self._daemon is None:
            return
        self._next_check = now_s + 1.0
        self.camera_restarts += supervise(list(self._daemon.cameras), self.restart_backoff_s)

    def close(self) -> None:
        for st in self.by_camera.values():
            st.stop()
        with self._lock:
            if self._log is not None:
                self._log.close()
                self._log = None

    def stats(self) -> dict:
        return {"cameras": {name: st.stats() for name, st in self.by_camera.items()},
                "camera_restarts": self.camera_restarts}

    # ------------------------------------------------------------------ cameras
    def _emit(self, rec: dict) -> None:
        with self._lock:
            if self._log is not None:
                self._log.write(rec)
        est = getattr(self._daemon, "estimation", None)
        if est is not None:
            est.on_vision(rec)

    def add(self, camera: str, node: int, calibration: dict[str, Any], stamp: Callable[[Any], int | None],
            where: str = "calibration") -> VisionStage:
        """A stage on the camera of that name; the calibration is validated here (CalibrationError)."""
        hist = self.pitch.setdefault(node, PitchHistory())
        self.progress.expect(node)
        st = VisionStage(camera, node, measurer_for(calibration, where), stamp, self._emit,
                         lockstep=self.lockstep, pitch=hist, progress=self.progress)
        st.start()
        self.by_camera[camera] = st
        return st


def sim_stamp(mcu_clock_start_us: int) -> Callable[[Any], int]:
    """The simulated camera: its capture time is simulation time; the MCU clock is start + t."""
    return lambda fr: int(mcu_clock_start_us) + int(round(float(fr.capture_time_s) * 1e6))


def clock_map_stamp(link: Any) -> Callable[[Any], int | None]:
    """A real camera (host time.monotonic() at capture) -> the wheel's MCU time through its clock map
    (TIME_SYNC); None until the map is valid."""
    def stamp(fr: Any) -> int | None:
        if not link.clock_map.valid:
            return None
        wall_us = (float(fr.capture_time_s) + (time.time() - time.monotonic())) * 1e6
        return int(round(link.clock_map.to_mcu_us(wall_us)))

    return stamp
