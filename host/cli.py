"""`wheelsink` command line: a lazy registry of subcommands.

The host's own commands are listed in `COMMANDS` (name -> "module:attr" of a `Command`); other packages
add theirs through the entry-point group `wheelsink.commands` (the simulator registers `demo`, `hil`,
`run`, `score` and `bench` in pyproject.toml). A command's module is imported only when that command
runs, so `wheelsink daemon` loads the daemon and nothing of the simulator; `wheelsink --help` (or an
unknown command) loads them all to list them. How to add a command: host/README.md.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points

ENTRY_POINT_GROUP = "wheelsink.commands"

# The host's commands: what runs on the rover computer. One line per command.
COMMANDS: dict[str, str] = {
    "daemon": "host.daemon.command:COMMAND",
    "config": "host.config_command:COMMAND",
    "terra": "host.terra.command:COMMAND",
    "calibrate-traffic": "host.traffic.command:COMMAND",
    "report": "host.report:COMMAND",
    "vision": "host.vision.command:COMMAND",
    "fusion": "host.fusion.command:COMMAND",
}


@dataclass(frozen=True)
class Command:
    """One `wheelsink` subcommand: its options and what it does (returns the exit status)."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e16 else f"{x:g}"


def number(kind: type[int] | type[float] = float, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False) -> Callable[[str], float]:
    """argparse type: a finite `kind` in [lo, hi] (lo excluded with `lo_open`); anything else is refused
    with the range, so the command ends with a one-line reason and status 2 instead of a traceback."""
    lo_txt = "-inf" if lo is None else _fmt(lo)
    hi_txt = "inf" if hi is None else _fmt(hi)
    rng = f"{'(' if lo_open or lo is None else '['}{lo_txt}, {hi_txt}{')' if hi is None else ']'}"

    def parse(v: str) -> float:
        try:
            x = kind(v)
        except (ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"{v!r} is not {'an integer' if kind is int else 'a number'}") from None
        ok = math.isfinite(x) and (lo is None or (x > lo if lo_open else x >= lo)) and (hi is None or x <= hi)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be a finite number in {rng}, got {v}")
        return x
    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


MAX_SECONDS = 1e6  # longest duration any command accepts (the scenario schema's limit for duration_s)
positive_float = number(float, 0.0, MAX_SECONDS, lo_open=True)  # seconds and other strictly positive values


def _load(target: str) -> Command:
    module, _, attr = target.partition(":")
    cmd = getattr(importlib.import_module(module), attr)
    if not isinstance(cmd, Command):
        raise TypeError(f"{target} is not a host.cli.Command")
    return cmd


def command_targets() -> dict[str, Callable[[], Command]]:
    """Every known command name -> a loader (nothing is imported until a loader is called)."""
    out: dict[str, Callable[[], Command]] = {name: (lambda t=t: _load(t)) for name, t in COMMANDS.items()}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in out:
            continue  # the host's own command wins over a plugin of the same name
        out[ep.name] = lambda ep=ep: _as_command(ep.load(), ep.value)
    return out


def _as_command(obj: object, where: str) -> Command:
    if not isinstance(obj, Command):
        raise TypeError(f"entry point {where} is not a host.cli.Command")
    return obj


def _chosen(argv: list[str]) -> str | None:
    """The subcommand named in argv (the first word that is not a global option)."""
    for a in argv:
        if a in ("-h", "--help"):
            return None
        if not a.startswith("-"):
            return a
    return None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with argv, only the command it names is loaded (all of them for help or errors)."""
    ap = argparse.ArgumentParser(prog="wheelsink", description="wheelsink: sinkage sensing for wheel-legged rovers")
    ap.add_argument("-v", "--verbose", action="store_true")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    targets = command_targets()
    chosen = _chosen(argv) if argv is not None else None
    for name in sorted(targets):
        if chosen in targets and name != chosen:
            sub.add_parser(name)  # listed, not loaded
            continue
        cmd = targets[name]()
        p = sub.add_parser(name, help=cmd.help, description=cmd.help)
        cmd.add_arguments(p)
        p.set_defaults(fn=cmd.run)
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    chosen, known = _chosen(argv), command_targets()
    if chosen is not None and chosen not in known:
        print(f"wheelsink: unknown command {chosen!r} (known: {', '.join(sorted(known))}). Commands of other "
              "packages are registered when they are installed (`make setup`, or `pip install -e .`).",
              file=sys.stderr)
        return 2
    args = build_parser(argv).parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.fn(args)
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # `python -m host.cli`: run the imported module, whose Command class the commands use
    from host.cli import main as _main

    sys.exit(_main())
