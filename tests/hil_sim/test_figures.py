"""The README's pictures are made by hil_sim/tools/figures.py: its vision montages come out of a real
measurement (the tool refuses a frame vision gives no result on)."""

from __future__ import annotations

import cv2

from hil_sim.tools import figures


def test_vision_montages(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    vb = cv2.imread(str(figures.vbds_figure(tmp_path, work)))
    rm = cv2.imread(str(figures.rimmed_figure(tmp_path, work)))
    w, h = figures.TILE_PX
    assert vb.shape == (2 * h, 3 * w, 3) and rm.shape == (2 * h, 2 * w, 3)
    # every stage tile has content (a debug stage that went missing would be a black tile)
    for img, n in ((vb, 5), (rm, 4)):
        cols = img.shape[1] // w
        tiles = [img[(i // cols) * h:(i // cols + 1) * h, (i % cols) * w:(i % cols + 1) * w] for i in range(n)]
        assert all(t[30:].std() > 5 for t in tiles)
