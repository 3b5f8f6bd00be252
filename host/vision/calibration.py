"""The vision calibration file: one versioned JSON document per camera, validated on load.

    {"format": "wheelsink-vision-calibration/1", "kind": "wheelleg" | "rimmed" | "tof",
     "method": "vbds" | "vbss" | "ncut" | "otsu" | "kmeans" | "tof",
     "image_size_px": [width, height], "created_utc": "...", ... method fields ...}

Each method's fields are documented in its module (`wheelleg.WheelLegCalibration`, ...) and in
README.md. A file that is missing, not JSON, of another format version or missing a field is
refused with `CalibrationError` and a one-line reason.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

FORMAT = "wheelsink-vision-calibration/1"
KIND_OF_METHOD = {"vbds": "wheelleg", "vbss": "wheelleg", "ncut": "rimmed", "otsu": "rimmed",
                  "kmeans": "rimmed", "tof": "tof"}


class CalibrationError(ValueError):
    """A calibration file cannot be used (the message says why)."""


def load(path: str | Path) -> dict[str, Any]:
    from host.json_file import read_json_file

    return check(read_json_file(path, "calibration", CalibrationError), str(path))


def check(doc: Any, where: str = "calibration") -> dict[str, Any]:
    if not isinstance(doc, dict):
        raise CalibrationError(f"{where}: not a JSON object")
    fmt = doc.get("format")
    if fmt != FORMAT:
        raise CalibrationError(f"{where}: format {fmt!r}, expected {FORMAT!r}")
    method = doc.get("method")
    if method not in KIND_OF_METHOD:
        raise CalibrationError(f"{where}: unknown method {method!r}")
    if doc.get("kind") != KIND_OF_METHOD[method]:
        raise CalibrationError(f"{where}: kind {doc.get('kind')!r} does not go with method {method!r}")
    size = doc.get("image_size_px")
    if size is None and doc["kind"] == "rimmed":
        return doc  # a rimmed calibration made from point pairs alone does not know the image size
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        raise CalibrationError(f"{where}: image_size_px must be [width, height] in pixels")
    return doc


def require(doc: dict[str, Any], name: str, where: str = "calibration", positive: bool = False) -> float:
    v = doc.get(name)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CalibrationError(f"{where}: {name} must be a finite number, got {v!r}")
    if positive and not v > 0:
        raise CalibrationError(f"{where}: {name} must be > 0, got {v}")
    return float(v)


def save(doc: dict[str, Any], path: str | Path) -> None:
    doc = {"format": FORMAT, **{k: v for k, v in doc.items() if k != "format"}}
    doc.setdefault("created_utc", time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    check(doc, str(path))
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")
