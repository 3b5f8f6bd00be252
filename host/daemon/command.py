"""`wheelsink daemon`: the host daemon on real or simulated ports (status lines, log, stats)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

from host.cli import MAX_SECONDS, Command, number, positive_float


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--serial", action="append", metavar="PATH",
                   help="serial port (repeat for several wheels)")
    p.add_argument("--can", action="append", metavar="SPEC",
                   help="CAN bus as INTERFACE:CHANNEL[@BITRATE], e.g. slcan:/dev/ttyACM0@500000 (repeatable)")
    p.add_argument("--baud", type=number(int, 1, 20_000_000), default=115200)
    p.add_argument("--log", help="JSON-lines log of every decoded message")
    p.add_argument("--out", help="directory for messages.jsonl and daemon_stats.json")
    p.add_argument("--duration", type=positive_float, help="stop after this many seconds")
    p.add_argument("--status-interval", type=positive_float, default=1.0)
    p.add_argument("--time-sync-period", type=number(float, 0.0, MAX_SECONDS), default=1.0,
                   help="seconds between TIME_SYNC pings; 0 off")
    p.add_argument("--camera", action="append", metavar="SPEC",
                   help="camera: device index or path, video file, gst:PIPELINE, folder:DATASET or "
                        "BACKEND:ARGS of a registered camera backend (repeatable)")
    p.add_argument("--vision", action="append", metavar="CALIB.json[@NODE]",
                   help="measure the i-th --camera with this vision calibration (`wheelsink vision calibrate`), "
                        "for wheel NODE (default: i + 1); results in vision.jsonl and to the fusion (repeatable)")
    p.add_argument("--traffic-config", metavar="FILE.toml",
                   help="wheel / traffic configuration (host/traffic/config.py; default: [WL], 50 kg R 15 cm)")
    p.add_argument("--traffic-model", metavar="MODEL.json",
                   help="fitted model from `wheelsink calibrate-traffic` (default: Eq. 11 with the Table 6 row)")
    p.add_argument("--vision-gap", metavar="GAP.json",
                   help="vision's measurement model from `wheelsink fusion derive-gap` (default: the built-in table, "
                        "derived in the simulator; host/fusion/README.md)")
    p.add_argument("--level", metavar="LEVEL.json",
                   help="the IMU's level offset per wheel from `wheelsink fusion level` (default: none)")
    p.add_argument("--no-estimation", action="store_true", help="decode and log only (no fusion / traffic stages)")
    p.add_argument("--mcap", metavar="FILE.mcap", help="MCAP recording (default with --out: OUT/run.mcap)")
    p.add_argument("--no-mcap", action="store_true", help="no MCAP file")
    p.add_argument("--foxglove", type=int, metavar="PORT",
                   help="serve the same channels live over Foxglove's WebSocket")
    p.add_argument("--quiet", action="store_true")


def run(args: argparse.Namespace) -> int:
    from can import CanError

    from host.daemon.core import Daemon
    from host.daemon.stages import StatusLines
    from host.sources.camera_worker import CameraWorker
    from host.sources.cameras import CameraError, open_camera_spec

    # A stop request (SIGTERM from a service manager) that comes while the ports are still being opened
    # is kept and honoured once the daemon runs: it still closes cleanly and writes its stats.
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    out = Path(args.out) if args.out else None
    log_path = Path(args.log) if args.log else (out / "messages.jsonl" if out else None)
    stats_path = out / "daemon_stats.json" if out else None
    if not args.serial and not args.can:
        print("wheelsink daemon: give at least one --serial PATH or --can SPEC", file=sys.stderr)
        return 2
    try:
        daemon = Daemon.for_serial(args.serial or [], args.baud, can_specs=args.can, log_path=log_path,
                                   stats_path=stats_path, time_sync_period_s=args.time_sync_period)
    except (ValueError, OSError, CanError, RuntimeError) as e:  # bad CAN spec, adapter not opened or held
        print(f"wheelsink daemon: {e}", file=sys.stderr)
        return 2
    if not args.no_estimation:
        from host.fusion.level import LevelFileError
        from host.fusion.pipeline import EstimationPipeline, attach
        from host.fusion.vision_gap import GapFileError
        from host.traffic import ConfigError, ModelError

        try:
            est_log = out / "estimates.jsonl" if out else None
            if est_log is None and log_path is not None:
                est_log = log_path.with_suffix(".estimates.jsonl")
            attach(daemon, EstimationPipeline.from_files(args.traffic_config, args.traffic_model,
                                                         vision_gap_path=args.vision_gap,
                                                         level_path=args.level), est_log)
        except (ConfigError, ModelError, GapFileError, LevelFileError) as e:
            print(f"wheelsink daemon: {e}", file=sys.stderr)
            daemon.close()
            return 2
    mcap = None if args.no_mcap else (Path(args.mcap) if args.mcap else (out / "run.mcap" if out else None))
    if mcap is not None or args.foxglove is not None:
        from host.record.foxglove_out import FoxgloveRecorder, attach_recorder

        try:
            attach_recorder(daemon, FoxgloveRecorder(mcap, args.foxglove))
        except (OSError, RuntimeError, ValueError) as e:
            print(f"wheelsink daemon: MCAP / foxglove output: {e}", file=sys.stderr)
            daemon.close()
            return 2
        if args.foxglove is not None and not args.quiet:
            print(f"foxglove: ws://127.0.0.1:{daemon.recorder.port}", flush=True)
    for i, spec in enumerate(args.camera or []):
        try:
            src = open_camera_spec(spec)
            src.open()  # fail now, with the reason, rather than in the worker
        except (CameraError, OSError) as e:
            print(f"wheelsink daemon: camera {spec!r}: {e}", file=sys.stderr)
            daemon.close()
            return 2
        daemon.add_camera(CameraWorker(src, out / f"camera{i}.jsonl" if out else None, name=spec))
    if not args.quiet:
        daemon.add_stage(StatusLines(args.status_interval))
    if args.vision and not args.no_estimation and not args.vision_gap and not args.quiet:
        print("wheelsink daemon: no --vision-gap: the fusion takes vision's gap to the true sinkage from the "
              "simulator's built-in table (DEFAULT_GAP); derive the rover's own with `wheelsink fusion derive-gap` "
              "(host/fusion/README.md)", file=sys.stderr)
    if args.vision:
        rc = _attach_vision(daemon, args.vision, out, log_path)
        if rc:
            daemon.close()
            return rc
    daemon.start_cameras()
    daemon.stop_event = stop
    try:
        daemon.run(args.duration)  # closes the daemon (stats written) however it ends
    except KeyboardInterrupt:
        daemon.close()
    if not args.quiet:
        print(json.dumps(daemon.stats(), indent=2))
    return 0


def _attach_vision(daemon, specs: list[str], out: Path | None, log_path: Path | None) -> int:
    """The real-time vision stage, one per camera (host/vision/stage.py); a bad calibration refuses to start."""
    from host.sources.cameras import OpenCVSource
    from host.vision import calibration as C
    from host.vision.stage import VisionStages, clock_map_stamp

    if len(specs) > len(daemon.cameras):
        print(f"wheelsink daemon: {len(specs)} --vision for {len(daemon.cameras)} --camera", file=sys.stderr)
        return 2
    vlog = out / "vision.jsonl" if out else (log_path.with_suffix(".vision.jsonl") if log_path else None)
    stages = VisionStages(vlog, lockstep=False)
    for i, spec in enumerate(specs):
        path, _, node_s = spec.partition("@")
        worker = daemon.cameras[i]
        try:
            wheel = int(node_s) if node_s else i + 1
        except ValueError as e:
            print(f"wheelsink daemon: --vision {spec!r}: {e}", file=sys.stderr)
            return 2

        def stamp(fr, node=wheel, worker=worker):
            # a device's frames carry the host clock: through that wheel's clock map to its MCU time
            if not (isinstance(worker.source, OpenCVSource) and worker.source.kind != "file"):
                return None
            link = next((lk for lk in daemon.links if lk.node_id == node), None)
            return None if link is None else clock_map_stamp(link)(fr)

        try:
            stages.add(worker.name, wheel, C.load(path), stamp, where=path)
        except ValueError as e:  # a bad node number; CalibrationError is a ValueError too
            print(f"wheelsink daemon: --vision {spec!r}: {e}", file=sys.stderr)
            return 2
    daemon.add_stage(stages)
    return 0


COMMAND = Command("daemon", "the host daemon on real or simulated ports", add_arguments, run)
