"""`cullreplant` entry point: a table of subcommands, each implemented in its own module.

Each command's module keeps its `add_arguments` cheap (no torch, no cv2 at import) and imports
its heavy parts inside `run`, so that `cullreplant tray` does not pay for importing torch.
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
    module: str  # "package.module" with add_arguments() and run()


COMMANDS: tuple[Command, ...] = (
    Command("demo", "run emulator, host and dashboard together on embedded defaults", "cullreplant.commands.demo"),
    Command("emulator", "run the PLC emulator (Modbus TCP/RTU, CANopen) with the conveyor and bench world", "cullreplant.commands.emulator"),
    Command("host", "run the host: camera, classifier, job over the bus, records", "cullreplant.commands.host"),
    Command("web", "run the host with the operator's dashboard (browser)", "cullreplant.commands.web"),
    Command("classify", "classify the cells of a tray image", "cullreplant.commands.classify"),
    Command("camera", "calibrate the camera's lens from chessboard photographs ([camera.lens])", "cullreplant.commands.camera"),
    Command("dataset", "build a cell-image data set from rendered scenes or photographs", "cullreplant.commands.dataset"),
    Command("train", "train the EfficientNet-CBAM cell classifier", "cullreplant.commands.train"),
    Command("eval", "evaluate a classifier checkpoint on a data set", "cullreplant.commands.eval"),
    Command("tray", "print a tray's cells with their centres (tray mm, machine mm when taught)", "cullreplant.commands.tray"),
    Command("pick-model", "predicted pick success from the paper's response surface", "cullreplant.commands.pick_model"),
    Command("plan-speeds", "the speeds and picking depth with the most good replacements per hour", "cullreplant.commands.plan_speeds"),
    Command("protocol", "print the bus contract (point map) as JSON, Markdown or EDS", "cullreplant.commands.protocol"),
    Command("conveyor", "print the conveyor's rule tables (--rules)", "cullreplant.commands.conveyor"),
    Command("passwd", "set the dashboard's operator or viewer password (stored hashed)", "cullreplant.commands.passwd"),
    Command("bench", "run the benchmarks under bench/ and print their figures", "cullreplant.commands.bench"),
    Command("config", "show the effective configuration or check a file", "cullreplant.commands.config"),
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
    from classifier.memory import keep_freed_image_memory

    keep_freed_image_memory()  # every command that analyses trays (host, demo, classify, dataset) runs in this process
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
