"""`wheelsink calibrate-traffic` ([WL] §5.1–5.2) on simulator runs of the world calibrated to [WL]'s sinkages."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from host.cli import main
from host.traffic import EtaModel
from host.traffic.model import TABLE6, TABLE8_EMPIRICAL_ETA_PCT

TOUR = """
name = "calib-tour"
duration_s = 26
[traffic]
preset = "table8"
[rover]
mcus = 1
[[section]]
name = "SSC-2"
length_m = 0.7
soil = "SSC-2"
[[section]]
name = "SSC-3"
length_m = 0.7
soil = "SSC-3"
[[section]]
name = "ES-1"
length_m = 0.6
soil = "ES-1"
[[section]]
name = "slipping"
length_m = 0.6
soil = "SSC-3"
slip = 0.2
"""


@pytest.fixture(scope="module")
def tour_run(tmp_path_factory) -> Path:
    from tests.conftest import run_scenario_text

    return run_scenario_text(tmp_path_factory.mktemp("calib"), TOUR, 26.0)


def test_fit_reproduces_the_papers_relation(tour_run, tmp_path, capsys):
    out = tmp_path / "model.json"
    assert main(["calibrate-traffic", str(tour_run), "--out", str(out), "--grid-steps", "3"]) == 0
    m = json.loads(out.read_text())
    # the world holds [WL]'s relation scaled to Table 3's SSC-3 (hil_sim/README.md): cb = Table 6 x 51.4 / 30.5
    ca6, cb6, _ = TABLE6[(50.0, 0.15)]
    z_ssc3 = (TABLE8_EMPIRICAL_ETA_PCT["SSC-3"] / 100 - ca6) / cb6
    assert m["empirical"]["cb_per_mm"] == pytest.approx(cb6 * z_ssc3 / 30.5, rel=0.25)
    assert m["empirical"]["ca"] == pytest.approx(1.0, abs=0.1)
    assert m["empirical"]["per_soil"]["ES-1"]["rmse_empirical"] < 0.06  # extrapolated, not fitted
    assert m["fit"]["runs"][0]["left_out"]["slip"] > 0  # the 20 % slip section is left out
    assert "slipping" not in json.dumps(m["empirical"]["per_soil"])
    assert len(m["grid"]) == 9 and any(g["in_band"] for g in m["grid"]) and not all(g["in_band"] for g in m["grid"])
    k1, k2 = m["generalized"]["k_eta_1_m_per_mm"], m["generalized"]["k_eta_2_m_per_mm_kg"]
    assert k1 < 0 and k2 < 0  # efficiency falls with sinkage, faster for heavier wheels
    model = EtaModel.load(out, 50.0, 0.15)
    assert model.predict(15.0) > model.predict(30.0) > model.predict(36.0) >= 0.0
    assert "written to" in capsys.readouterr().out


def test_bad_runs_are_refused_with_a_reason(tmp_path, tour_run, capsys):
    assert main(["calibrate-traffic", str(tmp_path), "--out", str(tmp_path / "m.json")]) == 2
    assert "no truth_midstance.csv" in capsys.readouterr().err
    assert main(["calibrate-traffic", str(tour_run), "--out", str(tmp_path / "m.json"), "--fit-soils", "ES-3,SSC-2",
                 "--grid-steps", "3"]) == 2
    assert "at least two of the fitting soils" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[wheel]\nradius_m = -1\n")
    assert main(["calibrate-traffic", str(tour_run), "--out", str(tmp_path / "m.json"),
                 "--traffic-config", str(bad)]) == 2
    assert "radius_m" in capsys.readouterr().err
