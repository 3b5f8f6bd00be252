"""The wheel-leg camera's soil profiles around the foot (hil_sim/cameras/wheelleg.py) and the run's camera spec."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil_sim.cameras import parse_camera_spec
from hil_sim.cameras.wheelleg import SOIL_SHAPES, WheelLegCamera, WheelLegSoilShape, WheelLegState, soil_shape


def test_heave_is_a_rim_without_a_rut_and_bulge_rut_is_antisymmetric():
    s = np.linspace(-60, 60, 241)
    heave, default = SOIL_SHAPES["heave"], SOIL_SHAPES["bulge-rut"]
    dh = heave.delta_mm(s, 0.14 * 40, 0.0)
    np.testing.assert_allclose(dh, dh[::-1], atol=1e-12)  # symmetric: the same rim ahead and behind
    assert dh.min() >= 0 and dh.max() == pytest.approx(5.6, rel=1e-3)
    assert abs(s[np.argmax(dh)]) == pytest.approx(13.0, abs=0.5)
    db = default.delta_mm(s, 0.06 * 40, 0.0)
    np.testing.assert_allclose(db, -db[::-1], atol=1e-12)  # bulge ahead = rut behind
    assert db[s > 0].max() == pytest.approx(2.4, rel=1e-3) and s[np.argmax(db)] == pytest.approx(14.0, abs=0.5)
    with pytest.raises(ValueError, match="unknown soil shape profile"):
        WheelLegSoilShape(profile="crater")
    with pytest.raises(ValueError, match="known: bulge-rut, heave"):
        soil_shape("crater")


def test_heave_raises_the_visible_interface_on_both_sides():
    st = WheelLegState(0.0, math.radians(4.0), 0.0, 40.0)
    default = WheelLegCamera("normal", 1).render(st, 0).truth
    heave = WheelLegCamera("normal", 1, shape=soil_shape("heave")).render(st, 0).truth
    assert default.sinkage_mm == heave.sinkage_mm == 40.0
    assert heave.eq5_sinkage_mm > 40.0 + 1.0  # the rim stands above the undisturbed level at both leg edges
    assert heave.eq5_sinkage_mm - default.eq5_sinkage_mm > 1.0


def test_camera_spec():
    kind, cond, kw = parse_camera_spec("wheelleg:shadow:soil=regolith:shape=heave")
    assert (kind, cond, kw["soil"], kw["shape"]) == ("wheelleg", "shadow", "regolith", SOIL_SHAPES["heave"])
    assert parse_camera_spec("wheelleg") == ("wheelleg", "normal", {})
    for bad, why in (("wheelleg:sunny", "unknown condition 'sunny'"), ("wheelleg:normal:shape=crater", "crater"),
                     ("wheelleg:normal:soil=mud", "unknown soil look 'mud'"), ("wheelleg:normal:lens=wide", "lens"),
                     ("wheelleg:soil=es1:glare", "the condition comes first")):
        with pytest.raises(ValueError, match=why):
            parse_camera_spec(bad)


def test_run_refuses_a_bad_camera_spec_before_starting(tmp_path, capsys):
    from host.cli import main

    rc = main(["run", "--scenario", "flat", "--duration", "1", "--out", str(tmp_path / "r"),
               "--camera", "wheelleg:normal:shape=crater"])
    assert rc == 2 and "wheelsink run: unknown wheel-leg soil shape 'crater'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
