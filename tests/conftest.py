"""Shared fixtures: paths, a guard that the posix firmware exists (make test builds it), the emulated SLCAN adapter."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from hil_sim.slcan import SlcanAdapter

# A shell that starts the suite as a background job (`make test &`, some CI runners) ignores SIGINT, and an
# ignored signal stays ignored across exec: the tools the tests start would then not stop on the SIGINT the
# tests send them (Ctrl-C is how a person stops `hil` / `demo`). A handler here is reset to the default in
# every child, so the children behave as from a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = Path(__file__).resolve().parent.parent
VECTORS = REPO / "protocol" / "vectors"
POSIX_FW = REPO / "build" / "posix" / "wheelsink_fw_posix"


def require_file(path: Path, how: str) -> None:
    """Skip locally when a build product is missing; in CI (CI=true) a missing product fails."""
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"{path} missing in CI ({how})")
        pytest.skip(f"{path} missing: {how}")


def run_scenario_text(tmp: Path, toml: str, duration_s: float, *args, **kwargs) -> Path:
    """Run a scenario given as TOML text on the posix firmware (written to tmp/s.toml); the run directory
    (tmp/run). Further arguments go to hil_sim.tools.run.run_scenario."""
    from hil_sim.tools.run import run_scenario

    require_file(POSIX_FW, "run `make posix`")
    (tmp / "s.toml").write_text(toml)
    run_scenario(str(tmp / "s.toml"), tmp / "run", duration_s, *args, **kwargs)
    return tmp / "run"


@pytest.fixture
def posix_fw() -> Path:
    require_file(POSIX_FW, "run `make posix`")
    return POSIX_FW


@pytest.fixture
def adapter():
    """The emulated SLCAN adapter on a pty, served by a thread (the host opens it with python-can)."""
    a = SlcanAdapter()
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            a.poll()
            time.sleep(0.002)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    yield a
    stop.set()
    t.join(2)
    a.close()
