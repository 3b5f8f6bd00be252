"""`wheelsink run`: simulator + daemon together in lockstep. The daemon opens the simulator's ports exactly
as it opens real ones (each MCU's serial pty, or the emulated SLCAN USB-CAN adapter for the CAN bus)."""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import logging
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from hil_sim.can_bus import candump_line
from hil_sim.runner import SimOptions, Simulation
from hil_sim.scenarios import get as get_scenario
from hil_sim.tools.common import SIM_SECONDS, add_sim_args, sim_errors, sim_options
from host.cli import Command
from host.daemon.core import Daemon

log = logging.getLogger(__name__)
CAN_BITRATE = 500_000
OUTPUTS = ("messages.jsonl", "estimates.jsonl", "run.mcap",
           "daemon_stats.json", "truth.csv", "truth_midstance.csv", "sim_summary.json",
           "camera.jsonl", "camera_truth.jsonl", "camera_summary.json", "candump.log", "vision.jsonl",
           "camera_node2.jsonl", "camera_truth_node2.jsonl")


def run_scenario(
    scenario: str,
    out_dir: Path,
    duration_s: float = 20.0,
    options: SimOptions | None = None,
    link: str = "serial",
    time_sync_period_s: float = 0.0,
    on_daemon_ready: Callable[[Daemon, Simulation], None] | None = None,
    on_step: Callable | None = None,
    camera: str | None = None,
    estimation: bool = True,
    traffic_config: str | Path | None = None,
    traffic_model: str | Path | None = None,
    vision_gap: str | Path | None = None,
    level: str | Path | None = None,
    mcap: bool = True,
    foxglove_port: int | None = None,
) -> dict:
    """Run a scenario through the whole chain; writes truth + daemon output into out_dir.

    link: "serial" (the daemon reads every MCU's pty) or "can" (it reads the CAN bus through the
    SLCAN adapter with python-can; every frame on the bus also goes to candump.log).
    camera: "wheelleg[:CONDITION][:soil=LOOK][:shape=PROFILE]" (hil_sim.cameras.parse_camera_spec) gives every
    wheel its 5 Hz wheel-leg camera: the daemon reads each
    through a camera source on its own thread (frames logged to camera.jsonl, camera_node<N>.jsonl for
    the second wheel; the simulator writes each frame's truth to camera_truth[_node<N>].jsonl), and the
    vision stage (host/vision/stage.py, lockstep: every frame) measures them with a zero-occlusion
    calibration made from soil-free frames of the same camera; results in vision.jsonl and to the
    fusion. Returns the simulator's summary. Ctrl-C stops the simulation early and still writes everything.
    estimation: the daemon's fusion and traffic stages (host/fusion/pipeline.py) with the wheel / traffic
    configuration and model files given (a bad file raises host.traffic.ConfigError / ModelError first), and
    vision's measurement model GAP.json (`wheelsink fusion derive-gap`; default DEFAULT_GAP; a bad file raises
    host.fusion.vision_gap.GapFileError first), and the IMU's level offset LEVEL.json (`wheelsink fusion level`;
    default none; a bad file raises host.fusion.level.LevelFileError first).
    """
    if camera:
        from hil_sim.cameras import parse_camera_spec

        parse_camera_spec(camera)  # a bad spec: ValueError with the reason, before anything starts
    pipeline = None
    if estimation:
        from host.fusion.pipeline import EstimationPipeline

        pipeline = EstimationPipeline.from_files(traffic_config, traffic_model, vision_gap_path=vision_gap,
                                                 level_path=level)
    if link not in ("serial", "can"):
        raise ValueError(f"link must be 'serial' or 'can', not {link!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for stale in OUTPUTS:
        (out_dir / stale).unlink(missing_ok=True)
    opts = options or SimOptions()
    if link == "can":
        opts.can = True
    with Simulation(get_scenario(scenario), opts, out_dir) as sim, contextlib.ExitStack() as stack:
        kw = {"log_path": out_dir / "messages.jsonl", "stats_path": out_dir / "daemon_stats.json",
              "time_sync_period_s": time_sync_period_s}
        if link == "serial":
            daemon = Daemon.for_serial(list(sim.pty_paths), **kw)
            for wl, node in zip(daemon.links, sim.nodes, strict=True):
                if not wl.source.open():
                    raise RuntimeError(f"cannot open {wl.name}: {wl.source.transport_stats(wl.name)['last_error']}")
                if not node.link.wait_for_reader(5.0):
                    raise RuntimeError(f"the daemon did not attach to the simulator's pty {wl.name}")
        else:
            daemon = Daemon.for_serial([], can_specs=[f"slcan:{sim.can_adapter.path}@{CAN_BITRATE}"], **kw)
            if not sim.wait_for_can_open(5.0):
                raise RuntimeError("the daemon did not open the simulated CAN adapter")
            # Every frame on the bus, both directions, as `candump -l` writes it (cantools decodes it).
            candump = stack.enter_context(open(out_dir / "candump.log", "w"))
            sim.can_bus.taps.append(lambda t, fid, data: candump.write(candump_line(t, fid, data)))
        if pipeline is not None:
            from host.fusion.pipeline import attach

            attach(daemon, pipeline, out_dir / "estimates.jsonl")
        if mcap or foxglove_port is not None:
            from host.record.foxglove_out import FoxgloveRecorder, attach_recorder

            attach_recorder(daemon, FoxgloveRecorder(out_dir / "run.mcap" if mcap else None, foxglove_port))
        feeds = _attach_cameras(camera, sim, daemon, out_dir, opts) if camera else []
        thread = threading.Thread(target=daemon.run, name="daemon", daemon=True)
        thread.start()
        if on_daemon_ready:
            on_daemon_ready(daemon, sim)
        try:
            summary = sim.run(duration_s, on_step=on_step)
        except KeyboardInterrupt:
            sim.stop_event.set()
            raise
        finally:
            # Let the daemon drain what is still in flight before stopping it: no lost data.
            deadline = time.monotonic() + 10.0
            while not _drained(daemon, sim, link) and time.monotonic() < deadline:
                time.sleep(0.01)
            if feeds:
                for feed in feeds:
                    feed.close()
                for worker in daemon.cameras:
                    worker.wait_ended(60.0)  # every frame taken is rendered, measured and logged
                per_node = [{**f.stats(), "spec": camera} for f in feeds]
                total = {**per_node[0], "frames_taken": sum(f["frames_taken"] for f in per_node),
                         "frames_dropped": sum(f["frames_dropped"] for f in per_node)}
                summary_extra = {"camera": total, "cameras": per_node}
                (out_dir / "camera_summary.json").write_text(json.dumps(summary_extra, indent=2) + "\n")
            daemon.stop_event.set()
            thread.join(timeout=5.0)
    return summary


def _attach_cameras(spec: str, sim: Simulation, daemon: Daemon, out_dir: Path, opts: SimOptions) -> list:
    """A wheel-leg camera per wheel (its own renderer seed), each measured by the lockstep vision stage."""
    from hil_sim.camera_feed import CameraFeed, SimCameraSource
    from hil_sim.cameras import make_camera, parse_camera_spec
    from host.sources.camera_worker import CameraWorker
    from host.vision.stage import VisionStages, sim_stamp

    kind, condition, cam_kwargs = parse_camera_spec(spec)
    if kind != "wheelleg":
        raise ValueError(f"camera {spec!r}: the simulated rover has wheel-leg cameras only (wheelleg[:CONDITION])")
    stages = VisionStages(out_dir / "vision.jsonl", lockstep=not opts.realtime)
    calibration = wheelleg_sim_calibration(opts.seed)
    feeds = []
    for i, node in enumerate(sim.nodes):
        cam = make_camera(kind, condition, opts.seed + i, **cam_kwargs)
        feed = CameraFeed(sim, node_id=node.node_id, rate_hz=cam.p.rate_hz)
        suffix = "" if i == 0 else f"_node{node.node_id}"
        source = SimCameraSource(cam, feed.state_fn, truth_path=out_dir / f"camera_truth{suffix}.jsonl")
        worker = CameraWorker(source, out_dir / f"camera{suffix}.jsonl", name=f"node{node.node_id}:{spec}")
        daemon.add_camera(worker)
        stages.add(worker.name, node.node_id, calibration, sim_stamp(opts.mcu_clock_start_us))
        feeds.append(feed)
    daemon.add_stage(stages)
    if stages.lockstep and daemon.estimation is not None:
        daemon.estimation.lockstep_vision(stages.progress)  # deterministic: results released at capture + D
    return feeds


def wheelleg_sim_calibration(seed: int) -> dict:
    """The wheel-leg vision calibration of the simulated camera, made as on the rover: soil-free frames
    (legs 15 mm above the soil) at five shaft angles, in normal light (made once per seed and process)."""
    import copy

    return copy.deepcopy(_wheelleg_sim_calibration(seed))


@functools.lru_cache(maxsize=4)
def _wheelleg_sim_calibration(seed: int) -> dict:
    import math

    from hil_sim.cameras.wheelleg import WheelLegCamera, WheelLegState
    from host.vision import calibration as C
    from host.vision import wheelleg as W

    cam = WheelLegCamera("normal", seed)
    frames = [(f"zero_{k}", cam.render(WheelLegState(0.1 * k, math.radians(a), 0.0, -15.0, ground_x_mm=50.0 * k),
                                       k).image) for k, a in enumerate((-30, -15, 0, 15, 30))]
    return C.check({"format": C.FORMAT, **W.calibrate(frames, "vbds", cam.p.mm_per_px).to_json()})


def _drained(daemon: Daemon, sim: Simulation, link: str) -> bool:
    if link == "can":
        return all(src.frames_in >= sim.can_adapter.frames_sent for src in daemon.sources)
    return all(wl.decoder_stats.bytes >= nd.link.bytes_written
               for wl, nd in zip(daemon.links, sim.nodes, strict=True))


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_sim_args(p)
    p.add_argument("--out", required=True)
    p.add_argument("--duration", type=SIM_SECONDS, default=20.0,
                   help="simulated seconds (a run past the scenario's end continues its last section)")
    p.add_argument("--via", choices=("serial", "can"), default="serial",
                   help="the daemon reads each MCU's serial pty, or the CAN bus through the SLCAN adapter")
    p.add_argument("--time-sync", action="store_true", help="send TIME_SYNC pings (breaks byte-identical runs)")
    p.add_argument("--camera", metavar="wheelleg[:CONDITION][:soil=LOOK][:shape=PROFILE]",
                   help="give every wheel its 5 Hz wheel-leg camera (CONDITION: normal, dark-led, glare, rocks-gravel, "
                        "shadow; LOOK: ssc3, ssc2, es1, es3, regolith, firm; PROFILE of the soil around the foot: "
                        "bulge-rut, heave)")
    p.add_argument("--traffic-config", metavar="FILE.toml", help="wheel / traffic configuration (host/traffic)")
    p.add_argument("--traffic-model", metavar="MODEL.json", help="fitted model from `wheelsink calibrate-traffic`")
    p.add_argument("--vision-gap", metavar="GAP.json",
                   help="vision's measurement model from `wheelsink fusion derive-gap` (default: the built-in table)")
    p.add_argument("--level", metavar="LEVEL.json",
                   help="the IMU's level offset per wheel from `wheelsink fusion level` (default: none)")
    p.add_argument("--no-estimation", action="store_true", help="the daemon decodes and logs only")
    p.add_argument("--no-mcap", action="store_true", help="no run.mcap beside messages.jsonl")
    p.add_argument("--foxglove", type=int, metavar="PORT", help="serve the run live over Foxglove's WebSocket")


@sim_errors
def run(args: argparse.Namespace) -> int:
    from hil_sim.tools.score import score

    t0 = time.monotonic()
    progress = None
    if sys.stderr.isatty():
        every = 250  # steps (5 s of simulated time)

        def progress(k: int, _truth) -> None:
            if k % every == 0 and k:
                sim_s = k / 50
                rate = sim_s / max(1e-9, time.monotonic() - t0)
                print(f"\r{args.scenario}: {sim_s:.0f} / {args.duration:.0f} s simulated ({rate:.0f}x real time)",
                      end="", file=sys.stderr, flush=True)
    from hil_sim.cameras import parse_camera_spec
    from host.fusion.level import LevelFileError
    from host.fusion.vision_gap import GapFileError
    from host.traffic import ConfigError, ModelError

    if args.camera:
        try:
            parse_camera_spec(args.camera)
        except ValueError as e:
            print(f"wheelsink run: {e}", file=sys.stderr)
            return 2

    try:
        summary = run_scenario(args.scenario, Path(args.out), args.duration, sim_options(args),
                               link=args.via, time_sync_period_s=1.0 if args.time_sync else 0.0,
                               camera=args.camera, on_step=progress, estimation=not args.no_estimation,
                               traffic_config=args.traffic_config, traffic_model=args.traffic_model,
                               vision_gap=args.vision_gap, level=args.level, mcap=not args.no_mcap,
                               foxglove_port=args.foxglove)
        if progress:
            print(file=sys.stderr)
    except KeyboardInterrupt:
        print("interrupted: partial run written to", args.out, file=sys.stderr)
        return 130
    except (ConfigError, ModelError, GapFileError, LevelFileError) as e:
        print(f"wheelsink run: {e}", file=sys.stderr)
        return 2
    wall = time.monotonic() - t0
    s = score(Path(args.out))
    fr = s["frames"]
    print(f"{args.scenario}: {summary['duration_s']:.1f} s simulated in {wall:.2f} s "
          f"({summary['duration_s'] / wall:.0f}x real time); frames {fr['decoded']}/{fr['expected']} decoded, "
          f"lost {fr['lost_total']} {fr['lost_by_cause']}; written to {args.out}")
    return 0


COMMAND = Command("run", "simulator + daemon in lockstep; writes estimates and truth to --out", add_arguments, run)
