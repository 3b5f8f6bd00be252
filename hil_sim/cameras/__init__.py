"""Camera renderers of the simulator: every frame comes with its exact ground truth and capture time.

- `wheelleg.WheelLegCamera`: [WL] wheel-leg side camera, 800x600 at 5 Hz, striped legs in soil.
- `rimmed.RimmedWheelCamera`: [RW] rimmed wheel, 640x480, dust-covered tyre, homography to the wheel.
- `tof.ToFCamera`: [TOF] 224x171 depth + 8-bit intensity, soil moving at the true ground speed.

`make_camera(kind, condition, seed)` builds one by name (`parse_camera_spec` reads a run's `--camera`
spec); `python -m hil_sim.cameras.export` writes a PNG + truth.json data set;
`hil_sim.cameras.bench.bench_render(kind, n)` measures render speed.
"""

from __future__ import annotations

KINDS: tuple[str, ...] = ("wheelleg", "rimmed", "tof")


def make_camera(kind: str, condition: str = "normal", seed: int = 0, **kwargs):
    """A renderer by kind name ('wheelleg', 'rimmed', 'tof')."""
    if kind == "wheelleg":
        from hil_sim.cameras.wheelleg import WheelLegCamera

        return WheelLegCamera(condition, seed, **kwargs)
    if kind == "rimmed":
        from hil_sim.cameras.rimmed import RimmedWheelCamera

        return RimmedWheelCamera(condition, seed, **kwargs)
    if kind == "tof":
        from hil_sim.cameras.tof import ToFCamera

        return ToFCamera(condition, seed, **kwargs)
    raise ValueError(f"unknown camera kind {kind!r}; known: {', '.join(KINDS)}")


def conditions(kind: str) -> tuple[str, ...]:
    if kind == "wheelleg":
        from hil_sim.cameras.wheelleg import CONDITIONS
    elif kind == "rimmed":
        from hil_sim.cameras.rimmed import CONDITIONS
    elif kind == "tof":
        from hil_sim.cameras.tof import CONDITIONS
    else:
        raise ValueError(f"unknown camera kind {kind!r}; known: {', '.join(KINDS)}")
    return CONDITIONS


def parse_camera_spec(spec: str) -> tuple[str, str, dict]:
    """'wheelleg[:CONDITION][:soil=LOOK][:shape=PROFILE]' -> (kind, condition, make_camera kwargs).

    LOOK: the soil's texture and colour (hil_sim.cameras.common.SOILS: ssc3 default, ssc2, es1, es3,
    regolith, firm); PROFILE: the disturbed surface around the foot (hil_sim.cameras.wheelleg.SOIL_SHAPES:
    bulge-rut default, heave). Raises ValueError with the reason."""
    kind, *parts = spec.split(":")
    condition = "normal"
    kwargs: dict = {}
    for i, part in enumerate(parts):
        key, eq, value = part.partition("=")
        if not eq:
            if i:
                raise ValueError(f"camera {spec!r}: the condition comes first, then KEY=VALUE options")
            condition = part or "normal"
            continue
        if kind != "wheelleg":
            raise ValueError(f"camera {spec!r}: options apply to the wheel-leg camera only")
        if key == "soil":
            from hil_sim.cameras.common import soil_look

            kwargs["soil"] = soil_look(value).name
        elif key == "shape":
            from hil_sim.cameras.wheelleg import soil_shape

            kwargs["shape"] = soil_shape(value)
        else:
            raise ValueError(f"camera {spec!r}: unknown option {key!r} (soil=LOOK, shape=PROFILE)")
    if kind in KINDS and condition not in conditions(kind):
        raise ValueError(f"camera {spec!r}: unknown condition {condition!r}; known: {', '.join(conditions(kind))}")
    return kind, condition, kwargs
