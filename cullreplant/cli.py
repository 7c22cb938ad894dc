"""`cullreplant` entry point: a table of subcommands, each implemented in its own module.

Commands are loaded lazily so that `cullreplant tray` does not pay for importing torch, and
a command whose part of the suite is not built yet refuses to run with a clear message
instead of printing anything that could be mistaken for a result.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from dataclasses import dataclass

from core.errors import UserError


@dataclass(frozen=True)
class Command:
    name: str
    summary: str
    module: str | None  # "package.module" with add_arguments() and run(); None = not built yet
    issue: int


COMMANDS: tuple[Command, ...] = (
    Command("demo", "run emulator, host and dashboard together on embedded defaults", "cullreplant.commands.demo", 8),
    Command("emulator", "run the PLC emulator (Modbus TCP/RTU, CANopen) with the conveyor and bench world", "cullreplant.commands.emulator", 6),
    Command("host", "run the host: camera, classifier, job over the bus, records", "cullreplant.commands.host", 8),
    Command("web", "run the host with the operator's dashboard (browser)", "cullreplant.commands.web", 9),
    Command("classify", "classify the cells of a tray image", "cullreplant.commands.classify", 3),
    Command("dataset", "build a cell-image data set from rendered scenes or photographs", "cullreplant.commands.dataset", 4),
    Command("train", "train the EfficientNet-CBAM cell classifier", "cullreplant.commands.train", 4),
    Command("eval", "evaluate a classifier checkpoint on a data set", "cullreplant.commands.eval", 4),
    Command("tray", "print a tray's cells with their centres (tray mm, machine mm when taught)", "cullreplant.commands.tray", 2),
    Command("pick-model", "predicted pick success from the paper's response surface", "cullreplant.commands.pick_model", 5),
    Command("plan-speeds", "the speeds and picking depth with the most good replacements per hour", "cullreplant.commands.plan_speeds", 15),
    Command("protocol", "print the bus contract (point map) as JSON, Markdown or EDS", "cullreplant.commands.protocol", 6),
    Command("conveyor", "print the conveyor's rule tables (--rules)", "cullreplant.commands.conveyor", 7),
    Command("passwd", "set the dashboard's operator or viewer password (stored hashed)", "cullreplant.commands.passwd", 9),
    Command("bench", "run the benchmarks under bench/ and print their figures", "cullreplant.commands.bench", 2),
    Command("config", "show the effective configuration or check a file", "cullreplant.commands.config", 2),
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cullreplant",
        description="Vision-guided culling and replanting of plug-tray seedlings.",
    )
    from cullreplant import __version__

    parser.add_argument("--version", action="version", version=f"cullreplant {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for command in COMMANDS:
        if command.module is None:
            help_text = f"{command.summary} [not built yet: issue #{command.issue}]"
            sub = subparsers.add_parser(command.name, help=help_text, description=help_text, add_help=True)
            sub.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
            sub.set_defaults(_command=command, _module=None)
        else:
            sub = subparsers.add_parser(command.name, help=command.summary, description=command.summary)
            module = importlib.import_module(command.module)
            module.add_arguments(sub)
            sub.set_defaults(_command=command, _module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    command: Command = args._command
    if args._module is None:
        print(
            f"cullreplant {command.name}: not built yet (issue #{command.issue}); nothing was run.",
            file=sys.stderr,
        )
        return 3
    try:
        return int(args._module.run(args) or 0)
    except UserError as exc:
        print(f"cullreplant {command.name}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # the reader (e.g. `| head`) went away: not an error of ours
        sys.stdout = open(os.devnull, "w")
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
