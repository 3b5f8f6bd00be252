"""The body's attitude on level ground ("level horizon" calibration): taken off the attitude slope observations.

The fusion reads the terrain's slopes from the mean body pitch and roll over a stance cycle (host/fusion/filter.py).
An IMU whose axes are not exactly those of the body frame (mounting, the accelerometer's residual bias) reads a
constant attitude on level ground, and the slope states would read it as terrain. `LevelOffset` is that constant
per wheel; `wheelsink fusion level RUN_DIR --out LEVEL.json` measures it from a run on known-level ground.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LevelOffset:
    """Mean body attitude (STATE pitch / roll) on level ground, rad; subtracted from the attitude slopes."""

    pitch_rad: float = 0.0
    roll_rad: float = 0.0
