"""Reading a JSON document a user hands the host (calibrations, GAP.json, LEVEL.json, MODEL.json): one place
for the reasons a file is refused, each one line naming the file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def read_json_file(path: str | Path, what: str, error: type[Exception]) -> Any:
    """The document in `path`, or `error` raised with a one-line reason: unreadable, not UTF-8 text, not JSON
    (with the line), nested too deeply. `what` names the kind of file in the message ("calibration", ...)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise error(f"cannot read {what} {p}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise error(f"{what} {p} is not JSON: not UTF-8 text") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise error(f"{what} {p} is not JSON: line {e.lineno}: {e.msg}") from None
    except RecursionError:
        raise error(f"{what} {p} is nested too deeply") from None
