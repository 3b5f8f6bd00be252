"""`wheelsink fusion derive-gap | level`: the fusion's tools for a rover team (host/fusion/README.md)."""

from __future__ import annotations

import argparse

from host.cli import Command


def add_arguments(p: argparse.ArgumentParser) -> None:
    from host.fusion import derive_gap, level

    sub = p.add_subparsers(dest="action", required=True)
    d = sub.add_parser("derive-gap", help="fit vision's gap g(θW) from hand-checked wheel-leg frames -> GAP.json",
                       description=derive_gap.__doc__.splitlines()[0])
    derive_gap.add_arguments(d)
    lv = sub.add_parser("level", help="the IMU's attitude on level ground per wheel, from a run -> LEVEL.json",
                        description=level.__doc__.splitlines()[0])
    level.add_arguments(lv)


def run(a: argparse.Namespace) -> int:
    from host.fusion import derive_gap, level

    return level.run(a) if a.action == "level" else derive_gap.run(a)


COMMAND = Command("fusion", "fusion tools: derive-gap (vision's measurement model from hand-checked frames), "
                  "level (the IMU's level offset from a run on level ground)",
                  add_arguments, run)
