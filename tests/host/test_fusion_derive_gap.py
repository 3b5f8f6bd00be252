"""`wheelsink fusion derive-gap` (host/fusion/derive_gap.py) and GAP.json (host/fusion/vision_gap.py).

The hand-checked frames come from a simulator data set (`hil_sim.cameras.export`) of a world the built-in
table was not derived on: the `heave` soil profile (a rim around the foot instead of bulge ahead / rut behind),
the regolith soil look, the `shadow` condition. The independent expectation is the renderer's own geometry:
[WL] Eq. 5 on the exact interface rows of each frame (`eq5_sinkage_mm`), fitted directly.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from host.cli import main
from host.fusion.vision_gap import DEFAULT_GAP, GAP_FORMAT, GapFileError, VisionGapModel, fit_vision_gap

VARIED = {"condition": "shadow", "soil": "regolith", "shape": "heave"}
VARIED_SPEC = "wheelleg:shadow:soil=regolith:shape=heave"


@pytest.fixture(scope="module")
def handcheck(tmp_path_factory) -> Path:
    from hil_sim.cameras.export import export

    out = tmp_path_factory.mktemp("handcheck") / "bin"
    # a soil bin: 120 frames over the stance at 5 Hz, 45 mm deep, another renderer seed than the runs below
    # (the end knots, ±36°, are the hand-over between two legs: their tied frames are left out, see below)
    export("wheelleg", VARIED["condition"], 120, out, seed=100, soil=VARIED["soil"], shape=VARIED["shape"],
           drive_kwargs={"sinkage_mid_mm": 45.0})
    return out


def _derive(capsys, *args: str) -> tuple[int, str, str]:
    rc = main(["fusion", "derive-gap", *args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_cli_recovers_the_true_gap_of_a_world_it_was_not_derived_on(handcheck, tmp_path, capsys):
    gap = tmp_path / "gap.json"
    rc, out, err = _derive(capsys, str(handcheck / "handcheck.csv"), "--calib",
                           str(handcheck / "vision_calibration.json"), "--out", str(gap))
    assert rc == 0, err
    low = _low_quality_rows(err)
    assert err.count("\n") == len(low)  # nothing else on stderr
    # left out are only hand-over frames, where two legs are equally near vertical (vision's quality < 0.5)
    theta = {i + 2: abs(float(r["theta_w_deg"])) for i, r in enumerate(_rows(handcheck))}  # file line -> |θW|
    assert len(low) <= 6 and all(theta[line] > 33.0 for line in low), (low, err)
    assert f"frames used {120 - len(low)} of 120 rows" in out
    model = VisionGapModel.load(gap)
    truth = json.loads((handcheck / "truth.json").read_text())["frames"]
    th = [f["truth"]["theta_w_rad"] for f in truth]
    z = [f["truth"]["sinkage_mm"] for f in truth]
    eq5 = [f["truth"]["eq5_sinkage_mm"] for f in truth]
    true_g = fit_vision_gap(th, z, eq5)  # the renderer's exact interface, no image processing
    np.testing.assert_allclose(model.rel_gap, true_g.rel_gap, atol=0.01)
    # a different world: the built-in table is off by > 5 % of the depth on the contact side (θW < 0)
    contact = [i for i, k in enumerate(model.theta_knots_rad) if -0.45 < k < -0.05]
    assert all(model.rel_gap[i] - DEFAULT_GAP.rel_gap[i] > 0.05 for i in contact)
    prov = model.provenance
    assert prov["frames_used"] == 120 - len(low) and prov["refused"] == 0 and prov["bad_rows"] == 0
    assert prov["residual_rms_mm"] < 0.5 * prov["vision_minus_truth_rms_mm"]
    assert len(prov["frames_per_knot"]) == 13 and prov["ridge_filled_knots_deg"] == []


def _low_quality_rows(err: str) -> list[int]:
    """File lines of the rows reported as `low quality: CSV:LINE IMAGE: quality Q`."""
    return [int(m) for m in re.findall(r"^low quality: .*?:(\d+) ", err, re.M)]


def _rows(handcheck: Path) -> list[dict]:
    with open(handcheck / "handcheck.csv") as f:
        return list(csv.DictReader(f))


def _write(path: Path, header: str, lines: list[str]) -> Path:
    path.write_text("\n".join([header, *lines]) + "\n")
    return path


def test_bad_rows_and_refused_images_are_reported_and_left_out(handcheck, tmp_path, capsys):
    import cv2

    rows = _rows(handcheck)
    img = lambda r: str(handcheck / r["image"])  # noqa: E731 — absolute paths: the CSV lives elsewhere
    good = [f"{img(r)},{r['theta_w_deg']},{r['pitch_deg']},{r['sinkage_mm']}" for r in rows]
    cv2.imwrite(str(tmp_path / "black.png"), np.zeros((600, 800, 3), np.uint8))
    bad = ["nope.png,0,0,40",  # line 2 of the file (header is 1)... placed after the good rows below
           f"{img(rows[0])},abc,0,40",
           f"{img(rows[0])},12,0",
           f"{img(rows[0])},12,0,-3",
           "black.png,5,0,40"]
    csv_p = _write(tmp_path / "hc.csv", "\ufeff# soil bin, 2026-12-15\nimage,theta_w_deg,pitch_deg,sinkage_mm",
                   good + bad)  # as a spreadsheet saves it: a byte-order mark first
    gap = tmp_path / "gap.json"
    rc, out, err = _derive(capsys, str(csv_p), "--calib", str(handcheck / "vision_calibration.json"), "--out", str(gap))
    assert rc == 0, err
    first_bad = 3 + len(good)  # comment line, header, then the good rows
    assert f"bad row: {csv_p}:{first_bad}: image nope.png not found" in err
    assert f"{csv_p}:{first_bad + 1}: theta_w_deg 'abc' is not a number" in err
    assert f"{csv_p}:{first_bad + 2}: 3 cells, the header has 4" in err
    assert f"{csv_p}:{first_bad + 3}: sinkage_mm -3 is outside [0, 300]" in err
    assert f"refused: {csv_p}:{first_bad + 4} black.png: black image" in err
    prov = VisionGapModel.load(gap).provenance
    low = _low_quality_rows(err)  # the hand-over frames, as in the test above
    assert (prov["rows"], prov["bad_rows"], prov["refused"], prov["frames_used"]) == (len(good) + 5, 4, 1,
                                                                                      len(good) - len(low))


def test_too_few_frames_per_knot_is_an_error_unless_filled(handcheck, tmp_path, capsys):
    rows = [r for r in _rows(handcheck) if abs(float(r["theta_w_deg"])) < 25]  # nothing near the stance's ends
    lines = [f"{handcheck / r['image']},{r['theta_w_deg']},{r['pitch_deg']},{r['sinkage_mm']}" for r in rows]
    csv_p = _write(tmp_path / "mid.csv", "image,theta_w_deg,pitch_deg,sinkage_mm", lines)
    calib = str(handcheck / "vision_calibration.json")
    gap = tmp_path / "gap.json"
    rc, _, err = _derive(capsys, str(csv_p), "--calib", calib, "--out", str(gap))
    assert rc == 2 and not gap.exists()
    assert "too few frames at knot(s) -36°" in err and "+36°" in err and "--fill-sparse-knots" in err
    rc, out, err = _derive(capsys, str(csv_p), "--calib", calib, "--out", str(gap), "--fill-sparse-knots")
    assert rc == 0, err
    assert "(ridge-filled)" in out
    filled = VisionGapModel.load(gap).provenance["ridge_filled_knots_deg"]
    assert -36.0 in filled and 36.0 in filled and 0.0 not in filled
    # a wrong header / a non-wheel-leg calibration: one line, status 2
    _write(tmp_path / "hdr.csv", "file,angle,depth", lines[:3])
    rc, _, err = _derive(capsys, str(tmp_path / "hdr.csv"), "--calib", calib, "--out", str(gap))
    assert rc == 2 and "header lacks image, theta_w_deg, sinkage_mm" in err


def test_gap_file_round_trip_and_malformed_files(tmp_path):
    p = tmp_path / "g.json"
    DEFAULT_GAP.save(p)
    assert VisionGapModel.load(p) == DEFAULT_GAP
    good = json.loads(p.read_text())
    cases = {
        "not json {": "is not JSON",
        json.dumps([1, 2]): "not a JSON object",
        json.dumps({**good, "format": "wheelsink-vision-gap/0"}): "expected 'wheelsink-vision-gap/1'",
        json.dumps({**good, "rel_gap": good["rel_gap"][:-1]}): "one gap per knot",
        json.dumps({**good, "knots_deg": list(reversed(good["knots_deg"]))}): "increasing",
        json.dumps({**good, "rel_gap": ["0.1"] * 13}): "rel_gap must be a list of numbers",
        json.dumps({**good, "rel_gap": [0.7] * 13}): "|gap| < 0.5",
        json.dumps({**good, "residual_sd_mm": None}): "residual_sd_mm must be a number",
        json.dumps({**good, "methods": []}): "methods must be a non-empty list",
        json.dumps({**good, "extra": 1}): "unknown field(s) extra",
        json.dumps({k: v for k, v in good.items() if k != "knots_deg"}): "knots_deg must be a list",
    }
    for text, why in cases.items():
        p.write_text(text)
        with pytest.raises(GapFileError, match=None) as e:
            VisionGapModel.load(p)
        assert why in str(e.value) and "\n" not in str(e.value), (text[:60], str(e.value))
    with pytest.raises(GapFileError, match="cannot read"):
        VisionGapModel.load(tmp_path / "missing.json")
    assert good["format"] == GAP_FORMAT


def test_daemon_and_run_reject_a_malformed_gap_file_at_start(tmp_path, capsys):
    bad = tmp_path / "gap.json"
    bad.write_text(json.dumps({"format": GAP_FORMAT, "methods": ["vbds"], "knots_deg": [0, 1],
                               "rel_gap": [0.0], "residual_sd_mm": 0.5}))
    rc = main(["daemon", "--serial", str(tmp_path / "no-such-port"), "--vision-gap", str(bad), "--quiet",
               "--duration", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and f"wheelsink daemon: {bad}: VisionGapModel needs ≥ 2 knots and one gap per knot" in err
    rc = main(["run", "--scenario", "flat-loose-ssc3", "--out", str(tmp_path / "run"), "--duration", "1",
               "--vision-gap", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2 and f"wheelsink run: {bad}: VisionGapModel needs" in err
    assert not (tmp_path / "run" / "messages.jsonl").exists()  # refused before anything ran


def test_fused_target_on_the_varied_world_needs_its_own_gap(handcheck, tmp_path, capsys):
    """(b) the flat-loose fused ratio with g derived from the varied world's hand-check frames, (c) with the
    built-in table: worse than either source alone."""
    from hil_sim.runner import SimOptions
    from hil_sim.tools.bench_estimation import fusion_errors
    from hil_sim.tools.run import run_scenario
    from tests.conftest import POSIX_FW, require_file

    require_file(POSIX_FW, "run `make posix`")
    gap = tmp_path / "gap.json"
    assert _derive(capsys, str(handcheck / "handcheck.csv"), "--calib", str(handcheck / "vision_calibration.json"),
                   "--out", str(gap))[0] == 0
    run = tmp_path / "run"
    run_scenario("flat-loose-ssc3", run, 12.0, SimOptions(seed=7), camera=VARIED_SPEC, vision_gap=gap, mcap=False)
    own = fusion_errors(run, 7, VisionGapModel.load(gap))
    default = fusion_errors(run, 7, DEFAULT_GAP)
    better = min(own["ir"], own["vision"])
    assert own["fused"] <= 0.7 * better, own
    assert default["fused"] > better and default["fused"] > 2 * own["fused"], (default, own)
    assert abs(own["fused_bias"]) < 0.5 < abs(default["fused_bias"])
    # the live daemon ran with --vision-gap GAP.json: its FUSED series is the off-line replay with that table
    from hil_sim.tools.bench_estimation import _jsonl, _vision_records
    from host.fusion.replay import replay

    msgs = [m for m in _jsonl(run / "messages.jsonl") if m.get("msg") in ("STATE", "STANCE_EVENT")]
    steps = {(s["node"], s["mcu_time_us"]): s["sinkage_mm"]
             for s in replay(msgs, _vision_records(run, 7)[0], vision_gap=VisionGapModel.load(gap))[0]}
    live = [e for e in _jsonl(run / "estimates.jsonl") if e.get("msg") == "FUSED"]
    assert len(live) == len(steps) > 500
    assert all(e["sinkage_mm"] == steps[(e["node"], e["mcu_time_us"])] for e in live)
    assert json.loads((run / "daemon_stats.json").read_text())["estimation"]["vision_gap"] == str(gap)
