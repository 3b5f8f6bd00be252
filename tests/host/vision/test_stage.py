"""The daemon's vision stage: drops in real time, every frame in lockstep, survives a throwing
method and a camera that goes away; pitch at the capture time."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from host.sources.camera_worker import CameraWorker
from host.sources.cameras import CameraError, CameraSource, CapturedFrame
from host.vision import result as R
from host.vision.stage import PitchHistory, VisionStage, supervise


@dataclass
class Frame:
    capture_time_s: float
    image: np.ndarray | None = None


def _stage(measure, lockstep, out):
    return VisionStage("cam", 1, lambda: measure, lambda fr: int(fr.capture_time_s * 1e6), out.append,
                       lockstep=lockstep, pitch=None)


def test_lockstep_measures_every_frame_in_order():
    out: list[dict] = []
    st = _stage(lambda fr, p: R.VisionResult("vbds", fr.capture_time_s, 1.0), True, out)
    for k in range(50):
        st.on_frame(Frame(k * 0.2))
    assert [r["capture_time_us"] for r in out] == [200_000 * k for k in range(50)]
    assert st.stats()["dropped"] == 0 and st.processed == 50


def test_real_time_drops_and_counts_what_it_cannot_keep_up_with():
    out: list[dict] = []
    gate = threading.Event()

    def slow(fr, p):
        gate.wait(2.0)
        return R.VisionResult("vbds", 1.0, 1.0)

    st = _stage(slow, False, out)
    st.start()
    t0 = time.monotonic()
    for k in range(30):
        st.on_frame(Frame(k * 0.2))  # never blocks the camera
    assert time.monotonic() - t0 < 1.0
    gate.set()
    deadline = time.monotonic() + 5
    while st.processed + st.dropped < 30 and time.monotonic() < deadline:
        time.sleep(0.01)
    st.stop()
    assert st.dropped > 0 and st.processed + st.dropped == 30 == st.frames_in
    assert len(out) == st.processed


def test_a_throwing_method_is_logged_and_the_stage_restarts():
    out: list[dict] = []
    calls = {"n": 0}

    def make():
        calls["n"] += 1

        def m(fr, p):
            if fr.capture_time_s == 0.4:
                raise RuntimeError("boom")
            return R.VisionResult("vbds", 2.0, 1.0)

        return m

    st = VisionStage("cam", 1, make, lambda fr: 0, out.append, lockstep=True)
    for k in range(5):
        st.on_frame(Frame(k * 0.2))
    assert st.errors == 1 and st.restarts == 1 and calls["n"] == 2
    assert [r["sinkage_mm"] for r in out] == [2.0, 2.0, None, 2.0, 2.0]
    assert out[2]["reason"].startswith(R.INTERNAL) and "boom" in out[2]["reason"]


def test_pitch_at_capture_time():
    h = PitchHistory()
    assert h.at(100) is None
    for k in range(10):
        h.add(k * 20_000, 0.01 * k)
    assert h.at(61_000) == 0.03 and h.at(None) == 0.09
    t = threading.Thread(target=lambda: (time.sleep(0.1), h.add(200_000, 0.5)))
    t.start()
    assert h.at(200_000, wait_s=2.0) == 0.5  # lockstep: waits for telemetry past the capture
    t.join()


def test_pitch_waits_for_a_nodes_first_telemetry_and_gives_up_once_on_a_silent_one():
    h = PitchHistory()  # a run's first frame, measured before the node's first STATE was read
    t = threading.Thread(target=lambda: (time.sleep(0.1), h.add(0, 0.02)))
    t.start()
    assert h.at(0, wait_s=2.0) == 0.02  # not None (which measured the frame with no pitch at all)
    t.join()
    assert h.wait_timeouts == 0
    silent = PitchHistory()
    assert silent.at(0, wait_s=0.05) is None and silent.wait_timeouts == 1
    assert silent.at(200_000, wait_s=30.0) is None and silent.wait_timeouts == 1  # stalled: no second wait
    silent.add(0, 0.01)  # telemetry again: the next frame waits again
    assert silent.at(20_000, wait_s=0.05) == 0.01 and silent.wait_timeouts == 2


class Vanishing(CameraSource):
    """A device that works, disappears (read fails, reopen fails), then comes back."""

    name = "vanishing"

    def __init__(self):
        super().__init__()
        self.k = 0
        self.gone = False

    def _open(self):
        if self.gone:
            raise CameraError("no such device")

    def _read(self):
        self.k += 1
        if self.k == 5:
            self.gone = True
            raise CameraError("device unplugged")
        return CapturedFrame(np.zeros((4, 4), np.uint8), self.k * 0.2)


def test_a_camera_that_disappears_is_restarted():
    src = Vanishing()
    w = CameraWorker(src, name="vanishing")
    got: list = []
    w.listeners.append(got.append)
    w.start()
    w._thread.join(2.0)
    assert not w._thread.is_alive() and w.error and len(got) == 4
    src.gone = False  # it is back
    assert supervise([w], backoff_s=0.0) == 1
    deadline = time.monotonic() + 2
    while len(got) < 8 and time.monotonic() < deadline:
        time.sleep(0.01)
    w.stop()
    assert len(got) >= 8


def test_the_daemon_stage_routes_frames_and_pitch(tmp_path):
    """VisionStages as a daemon stage: STATE pitch per node, frames by camera name, records to the log."""
    import json
    from types import SimpleNamespace

    from host.vision.stage import VisionStages

    seen = []

    def measure_factory():
        return lambda fr, pitch: (seen.append(pitch), R.VisionResult("vbds", 1.5, 0.9))[1]

    vs = VisionStages(tmp_path / "vision.jsonl", lockstep=True)
    vs.attach(SimpleNamespace(cameras=[], estimation=None))
    vs.by_camera["cam"] = VisionStage("cam", 2, measure_factory, lambda fr: 400_000, vs._emit, lockstep=True,
                                      pitch=vs.pitch.setdefault(2, PitchHistory()))
    link = SimpleNamespace(node_id=2, last_mcu_time_us=400_000)
    vs.on_message(link, SimpleNamespace(msg=SimpleNamespace(NAME="STATE", pitch_rad=0.07)))
    vs.on_frame("cam", Frame(0.4))
    vs.on_frame("other", Frame(0.4))  # a camera without a stage: ignored
    vs.close()
    recs = [json.loads(x) for x in (tmp_path / "vision.jsonl").read_text().splitlines()]
    assert seen == [0.07] and len(recs) == 1
    assert recs[0]["node"] == 2 and recs[0]["capture_time_us"] == 400_000 and recs[0]["sinkage_mm"] == 1.5
    assert vs.stats()["cameras"]["cam"]["processed"] == 1
