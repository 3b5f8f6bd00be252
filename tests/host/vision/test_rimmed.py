"""Rimmed wheel: normalized cuts vs the Otsu / k-means baselines on the simulator's rimmed camera,
calibration (point pairs, checkerboard), and bad input. Per-condition figures: `make bench`."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from hil_sim.cameras.drive import RimmedDrive
from hil_sim.cameras.rimmed import RimmedWheelCamera
from host.vision import calibration as C
from host.vision import camera_calibration as CC
from host.vision import result as R
from host.vision import rimmed as RM


def point_pairs(cam: RimmedWheelCamera) -> tuple[np.ndarray, np.ndarray]:
    """Six-plus wheel-plane points (x right, y up) and their pixels (the simulator's X is to the left)."""
    mm = np.array([[x, y] for x in (-90.0, 0.0, 90.0) for y in (-60.0, 0.0, 60.0)])
    return cam.wheel_to_image(np.column_stack([-mm[:, 0], mm[:, 1]])), mm


@pytest.fixture(scope="module")
def cam() -> RimmedWheelCamera:
    return RimmedWheelCamera("normal", 0)


def cal_for(cam: RimmedWheelCamera, method: str) -> RM.RimmedCalibration:
    px, mm = point_pairs(cam)
    return RM.calibrate(method, (640, 480), 110.0, 40.0, px, mm)


def errors(cam, method: str, n: int = 5):
    cal = cal_for(cam, method)
    out = []
    for i in range(n):
        fr = cam.render(RimmedDrive().state(2.5 * i), i)
        r = RM.measure(fr.image, cal)
        out.append(math.inf if r.sinkage_mm is None else abs(r.sinkage_mm - fr.truth.sinkage_mm))
        if method == "ncut" and r.sinkage_mm is not None and fr.truth.tia_entry_rad is not None \
                and r.tia_entry_deg is not None:
            assert abs(r.tia_entry_deg - math.degrees(fr.truth.tia_entry_rad)) < 15
    return np.array(out)


def test_homography_from_points_is_the_cameras(cam):
    cal = cal_for(cam, "ncut")
    assert cal.homography_rms_px < 1e-6
    sim = cam.homography() @ np.diag([-1.0, 1.0, 1.0])  # x right = -X
    assert np.allclose(cal.homography, sim / sim[2, 2], rtol=1e-6, atol=1e-6)


def test_ncut_within_3mm_in_normal_light(cam):
    e = errors(cam, "ncut")
    ok = np.isfinite(e)
    assert ok.sum() >= 4 and np.mean(e[ok]) <= 3.0, e


def test_ncut_beats_the_baselines_over_the_lighting_conditions():
    """Pooled over normal, very low and non-uniform light (a frame without a measurement counts as
    worst): normalized cuts ahead of Otsu and k-means ([RW] Figs. 3-6)."""
    e = {m: [] for m in RM.METHODS}
    for cond in ("normal", "very-low-light", "non-uniform-light"):
        c = RimmedWheelCamera(cond, 0)
        for m in RM.METHODS:
            e[m] += list(errors(c, m, 3))
    for base in ("otsu", "kmeans"):
        assert np.median(e["ncut"]) < np.median(e[base]), (e["ncut"], e[base])


def test_sinkage_past_the_rim():
    """[RW] §V: deeper than R - r (70 mm) the boundary crosses the masked inner rim; the line is fitted to its
    parts on the tyre, the result says so (`past_rim`), and it stays within 3 mm where Otsu / k-means do not."""
    cam = RimmedWheelCamera("normal", 3)  # a renderer seed the bench does not use
    drive = RimmedDrive(sinkage_mean_mm=80.0)  # 70-90 mm
    cals = {m: cal_for(cam, m) for m in RM.METHODS}
    err = {m: [] for m in RM.METHODS}
    for i in range(8):
        fr = cam.render(drive.state(2.0 * i), i)
        assert fr.truth.sinkage_mm > 70.0
        for m, cal in cals.items():
            r = RM.measure(fr.image, cal)
            err[m].append(math.inf if r.sinkage_mm is None else abs(r.sinkage_mm - fr.truth.sinkage_mm))
            if m == "ncut" and r.sinkage_mm is not None:
                assert r.extra["past_rim"] is (r.sinkage_mm > 70.0), (r.sinkage_mm, r.extra)
    e = np.array(err["ncut"])
    ok = np.isfinite(e)  # a boundary that is not a line is refused, as in the other conditions (make bench)
    assert ok.sum() >= 6 and np.mean(e[ok]) <= 3.0, e
    for base in ("otsu", "kmeans"):
        assert np.median(e) < np.median(err[base]), (e, err[base])


def test_boundary_rows_refined_to_the_colour_step():
    """A blurred soil-tyre edge at a known sub-pixel row per column: points placed several rows off
    (as superpixel borders are) move to it; a texture edge of the opposite sign is not taken."""
    h, w = 60, 40
    soil, tyre = np.array([60.0, 20.0, 30.0], np.float32), np.array([20.0, 0.0, 0.0], np.float32)
    edge = 30.3 + 0.1 * np.arange(w)  # boundary row (pixel-centre convention) per column
    rows = np.arange(h)[:, None]
    frac = 1.0 / (1.0 + np.exp(-(rows - edge[None, :]) / 0.8))  # 0 above (tyre), 1 below (soil)
    luv = (tyre + frac[:, :, None] * (soil - tyre)).astype(np.float32)
    # above row 24 something twice as far from the tyre as the soil is, on the soil's side: a stronger
    # colour step than the boundary's, but of the other sign (tyre-to-soil going up)
    luv[:24] = soil + (soil - tyre)
    pts = np.column_stack([np.arange(w), np.rint(edge) + np.tile([-5.5, 4.5], w // 2)])
    out = RM.refine_rows(luv, pts, 8, (soil, tyre))
    assert np.allclose(out[:, 0], pts[:, 0])
    assert np.max(np.abs(out[:, 1] - edge)) < 0.15, out[:, 1] - edge


def test_fiedler_vector_is_the_generalized_eigenvector():
    """The shift-invert Lanczos Fiedler vector (graphs of > 60 nodes) against scipy's dense generalized
    eigensolver on a grid graph with random weights (a RAG's sparsity), and the small-graph path."""
    from scipy.linalg import eigh

    rng = np.random.default_rng(3)
    # 36 nodes: dense path; 100 (dense Cholesky) and 289 (sparse LU) nodes: Lanczos; 289 nodes in two
    # components (lambda_2 = 0: the vector is the components' indicator, D-orthogonal to 1)
    for side, split in ((6, False), (10, False), (17, False), (17, True)):
        n = side * side
        idx = np.arange(n).reshape(side, side)
        i = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
        j = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
        if split:  # no edges across between columns 7 and 8
            keep = ~((i % side == 7) & (j % side == 8))
            i, j = i[keep], j[keep]
        wv = rng.uniform(0.05, 1.0, i.size)
        w = np.zeros((n, n))
        w[i, j] = wv
        w += w.T
        deg = w.sum(axis=1)
        y = RM._fiedler(w, deg, (i, j, wv))
        assert y is not None
        _, vecs = eigh(np.diag(deg) - w, np.diag(deg), subset_by_index=[1, 1])
        ref = vecs[:, 0] - (vecs[:, 0] @ deg) / deg.sum()  # the Ncut constraint y' D 1 = 0 (lambda_2 = 0:
        # eigh's null-space vector mixes in the constant)
        cos = abs(y @ (deg * ref)) / math.sqrt((y @ (deg * y)) * (ref @ (deg * ref)))
        assert cos > 1 - 1e-9, (n, cos)


def test_zero_sinkage_is_a_measurement():
    cam = RimmedWheelCamera("zero-sinkage", 0)
    cal = cal_for(cam, "otsu")
    fr = cam.render(RimmedDrive().state(0.0), 0)
    r = RM.measure(fr.image, cal)
    assert r.sinkage_mm == 0.0 and r.tia_entry_deg is None and r.tia_exit_deg is None
    assert r.to_json()["tia_entry_deg"] is None


@pytest.mark.parametrize("img,reason", [
    (np.zeros((480, 640, 3), np.uint8), R.BLACK), (np.full((480, 640, 3), 255, np.uint8), R.SATURATED),
    (np.full((480, 640, 3), 90, np.uint8), R.BLANK), (np.zeros((600, 800, 3), np.uint8) + 80, R.WRONG_SIZE)])
def test_bad_frames(cam, img, reason):
    assert RM.measure(img, cal_for(cam, "ncut")).reason.startswith(reason)


def _board_views(tmp_path, k: np.ndarray, dist: np.ndarray) -> None:
    """Synthetic checkerboard photos: a 10x7-square board (9x6 inner corners) in 5 poses, distorted."""
    sq = 40
    board = np.kron((np.indices((7, 10)).sum(axis=0) % 2).astype(np.uint8) * 255, np.ones((sq, sq), np.uint8))
    board = cv2.copyMakeBorder(board, sq, sq, sq, sq, cv2.BORDER_CONSTANT, value=255)
    bh, bw = board.shape
    for i, (rx, ry, rz, tz) in enumerate([(0.2, -0.3, 0.1, 900), (-0.3, 0.2, -0.2, 950), (0.1, 0.4, 0.3, 1000),
                                          (-0.2, -0.2, 0.0, 850), (0.35, 0.1, -0.1, 1100)]):
        rvec = np.array([rx, ry, rz])
        tvec = np.array([-bw / 2, -bh / 2, tz], float)
        rot, _ = cv2.Rodrigues(rvec)
        # undistorted homography board px -> image, then distort by remapping through undistortPoints
        hmat = k @ np.column_stack([rot[:, 0], rot[:, 1], rot @ np.zeros(3) + tvec])
        v, u = np.mgrid[0:480, 0:640].astype(np.float32)
        und = cv2.undistortPoints(np.dstack([u, v]).reshape(-1, 1, 2), k, dist, P=k).reshape(480, 640, 2)
        inv = np.linalg.inv(hmat)
        q = np.dstack([und, np.ones((480, 640))]) @ inv.T
        mx, my = (q[..., 0] / q[..., 2]).astype(np.float32), (q[..., 1] / q[..., 2]).astype(np.float32)
        img = cv2.remap(board, mx, my, cv2.INTER_LINEAR, borderValue=128)
        cv2.imwrite(str(tmp_path / f"board_{i}.png"), img)


def test_checkerboard_intrinsics(tmp_path):
    k = np.array([[700.0, 0, 320], [0, 700.0, 240], [0, 0, 1]])
    dist = np.array([-0.15, 0.05, 0, 0, 0])
    _board_views(tmp_path, k, dist)
    out = CC.intrinsics_from_checkerboards(tmp_path, CC.parse_board("9x6x40"))
    assert out["reprojection_rms_px"] < 0.5
    assert abs(np.array(out["intrinsics"])[0, 0] - 700) < 15
    assert abs(out["dist_coeffs"][0] + 0.15) < 0.05
    with pytest.raises(CC.CameraCalibrationError):
        CC.intrinsics_from_checkerboards(tmp_path, CC.parse_board("5x4x10"))


def test_cli_rimmed(cam, tmp_path, capsys):
    from host.cli import main

    px, mm = point_pairs(cam)
    (tmp_path / "p.csv").write_text("".join(f"{u},{v},{x},{y}\n" for (u, v), (x, y) in zip(px, mm, strict=True)))
    fr = cam.render(RimmedDrive().state(0.0), 0)
    cv2.imwrite(str(tmp_path / "f.png"), fr.image)
    out = tmp_path / "rw.json"
    assert main(["vision", "calibrate", "--method", "ncut", "--wheel-radius-mm", "110", "--rim-radius-mm", "40",
                 "--points", str(tmp_path / "p.csv"), "--out", str(out)]) == 0
    doc = C.load(out)
    assert doc["image_size_px"] is None and doc["homography_reprojection_rms_px"] < 1e-3
    capsys.readouterr()
    dbg = str(tmp_path / "d")
    assert main(["vision", "measure", "--calib", str(out), "--debug", dbg, str(tmp_path / "f.png")]) == 0
    line = json.loads(capsys.readouterr().out)
    assert set(line) >= {"file", "sinkage_mm", "tia_entry_deg", "tia_exit_deg", "quality"}
    assert line["sinkage_mm"] is None or abs(line["sinkage_mm"] - fr.truth.sinkage_mm) < 6
    for stage in ("superpixels", "segments", "boundary"):
        assert (tmp_path / "d" / f"f_{stage}.png").exists()
    (tmp_path / "bad.csv").write_text("1,2,3\n")
    assert main(["vision", "calibrate", "--method", "ncut", "--wheel-radius-mm", "110", "--rim-radius-mm", "40",
                 "--points", str(tmp_path / "bad.csv"), "--out", str(out)]) == 2
