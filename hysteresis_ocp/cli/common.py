"""Options and checks shared by the subcommands."""
from __future__ import annotations

import argparse
import math

from ..config import load_config
from ..errors import InputError


def add_config_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="PATH", default=None,
                   help="design config (YAML); default: the packaged oty77.yaml")
    p.add_argument("--plant", metavar="PATH", default=None,
                   help="config of the rig to simulate; default: the design config")


def add_output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="DIR", default=None, help="output folder")
    p.add_argument("--force", action="store_true",
                   help="replace the contents of an existing output folder")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")


def load_design_and_plant(args):
    design = load_config(args.config)
    plant = design if args.plant is None else load_config(args.plant)
    return design, plant


def check_positive(value: float, option: str) -> None:
    if not (value > 0 and math.isfinite(value)):
        raise InputError(f"{option} {value:g}: must be > 0 and finite")
