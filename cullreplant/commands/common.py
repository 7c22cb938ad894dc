"""Options and parsing shared by several subcommands."""

from __future__ import annotations

import argparse

from core.config import MachineConfig, load_config
from core.errors import UserError


def add_config_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML file over the built-in defaults")


def config_from(args: argparse.Namespace) -> MachineConfig:
    return load_config(getattr(args, "config", None))


def parse_point(text: str, what: str) -> tuple[float, float]:
    """'X,Y' in millimetres."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        return (float(parts[0]), float(parts[1]))
    except ValueError:
        raise UserError(f"{what}: expected X,Y in mm (e.g. 736.0,146.0), got {text!r}") from None
