"""VBDS on frames of simulated runs where it once was confidently wrong (host/vision/README.md, "Confident
wrong numbers"). Each frame is rendered here, deterministically, from the world state the run's camera
saw: the state's values are those of the run's truth.csv at that instant (`wheelsink run --scenario S
--seed N`, node, capture time), the renderer seed is the run's seed + node - 1 (hil_sim/tools/run.py),
the frame index is the capture's, and the pitch is the node's STATE pitch at the capture, as the daemon
gives it; the calibration is the run's own (`wheelleg_sim_calibration(seed)`, for every node). The expectation is the
renderer's truth of that frame (`eq5_sinkage_mm`, what the image shows)."""

from __future__ import annotations

import pytest

from hil_sim.cameras.wheelleg import WheelLegCamera, WheelLegState
from hil_sim.tools.run import wheelleg_sim_calibration
from host.vision import wheelleg as W
from host.vision.stage import measurer_for

MIN_QUALITY = 0.5  # the fusion's threshold: below it a result gets no weight

# (run, node, seed of the run, frame index, WheelLegState fields from truth.csv, STATE pitch rad)
CLEAR = [  # one stance leg, both sides visible: must be measured from both sides, confidently and right
    ("flat-loose-ssc3 seed 3 node 1 t=39.4 s (was 92.08 mm, q 0.79: a side's contour ended on stripes)", 3, 1, 197,
     (39.4, 23.8758490, 0.0035377, 47.4149, 3939.9642, 0.0), 0.006352586671710014),
    ("flat-dense-ssc3 seed 3 node 1 t=39.4 s (was 54.28 mm, q 0.85: one side's stripe end on a dip)", 3, 1, 197,
     (39.4, 23.8758490, 0.0066124, 30.9417, 3939.9330, 0.0), 0.009447460994124413),
    ("flat-loose-ssc3 seed 4 node 1 t=39.4 s (was 48.12 mm against 45.99 shown, q 0.76: one side only)", 4, 1, 197,
     (39.4, 23.8758490, 0.0065024, 47.6232, 3939.9389, 0.0), 0.009856825694441795),
    ("slope-ssc3 seed 4 node 2 t=31.0 s (was 28.31 mm against 29.13 shown, q 0.77: one side only)", 4, 2, 155,
     (31.0, 18.8748109, -0.0019710, 30.0144, 3100.0167, 0.0), -0.0023969877511262894),
]
HARD = [  # must not be confidently wrong (measured right, or quality < 0.5, or refused)
    # two legs ~36 deg either side of down: the wheel's stance leg depends on the pitch's last 0.2 deg
    ("flat-loose-ssc3 seed 3 node 1 t=1.0 s (was 47.47 mm against 44.34 shown, q 0.59)", 3, 1, 5,
     (1.0, 0.6059860, -0.0240729, 47.3890, 99.5644, 0.0), -0.020911073312163353, "normal"),
    ("slope-ssc3 seed 4 node 2 t=17.4 s (was 31.92 mm against 5.71 shown, q 0.65)", 4, 2, 87,
     (17.4, 10.7982293, 0.1183374, 5.4803, 1739.4500, 0.122173), 0.11473187804222107, "normal"),
    # the same world as a CLEAR frame, with --camera wheelleg:shadow
    ("slope-ssc3 seed 4 node 2 t=31.0 s, shadow (was 108.29 mm against 29.13 shown, q >= 0.5)", 4, 2, 155,
     (31.0, 18.8748109, -0.0019710, 30.0144, 3100.0167, 0.0), -0.0023969877511262894, "shadow"),
]


def _frame(seed: int, node: int, index: int, state: tuple, condition: str = "normal") -> tuple:
    t, shaft, pitch, sink, hub_x, terrain = state
    cam = WheelLegCamera(condition, seed + node - 1)
    fr = cam.render(WheelLegState(t, shaft, pitch, sink, ground_x_mm=hub_x, terrain_pitch_rad=terrain), index)
    return fr.image, fr.truth.eq5_sinkage_mm


def _measure(seed: int, image, pitch_rad: float):
    cal = W.WheelLegCalibration.from_json(wheelleg_sim_calibration(seed))  # the run's, one for all nodes
    return W.measure(image, cal, pitch_rad=pitch_rad)


@pytest.mark.parametrize("where,seed,node,index,state,pitch", CLEAR, ids=[c[0].split(" (")[0] for c in CLEAR])
def test_clear_frames_are_measured_right(where, seed, node, index, state, pitch):
    image, shown = _frame(seed, node, index, state)
    r = _measure(seed, image, pitch)
    assert r.sinkage_mm is not None, f"{where}: {r.reason}"
    assert r.quality >= MIN_QUALITY, f"{where}: {r.quality} {r.extra}"
    assert abs(r.sinkage_mm - shown) <= 1.0, f"{where}: {r.sinkage_mm:.2f} mm, shown {shown:.2f} {r.extra}"
    assert r.extra["sides"] == 2


@pytest.mark.parametrize("where,seed,node,index,state,pitch,condition", HARD, ids=[c[0].split(" (")[0] for c in HARD])
def test_hard_frames_are_never_confidently_wrong(where, seed, node, index, state, pitch, condition):
    image, shown = _frame(seed, node, index, state, condition)
    r = _measure(seed, image, pitch)
    confident = r.sinkage_mm is not None and r.quality >= MIN_QUALITY
    assert not confident or abs(r.sinkage_mm - shown) <= 2.0, f"{where}: {r.sinkage_mm} q{r.quality}, shown {shown:.2f}"


def test_the_stage_measures_like_the_run():
    """The run's vision stage wraps the same measure() (so the frames above are the run's results)."""
    seed, node, index, state, pitch = CLEAR[0][1:]
    image, shown = _frame(seed, node, index, state)

    class Frame:
        pass

    fr = Frame()
    fr.image = image
    r = measurer_for(wheelleg_sim_calibration(seed))()(fr, pitch)
    assert r.sinkage_mm is not None and abs(r.sinkage_mm - shown) <= 1.0
