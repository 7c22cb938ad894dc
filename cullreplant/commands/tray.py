"""`cullreplant tray SPEC`: every cell of a tray with its centre, for checking a teach-in by hand."""

from __future__ import annotations

import argparse
import json

from core.errors import UserError
from core.teach import TrayFrame
from cullreplant.commands.common import add_config_option, config_from, parse_point


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", metavar="SPEC", help="preset hole count (21 32 50 72 105 128 200 288) or ROWSxCOLS")
    parser.add_argument(
        "--teach",
        nargs=3,
        metavar="X,Y",
        help="machine X,Y (mm) of cells (1,1), (1,N) and (M,1), in that order",
    )
    parser.add_argument(
        "--station",
        choices=("work_station", "supply"),
        help="machine coordinates from this station of the configuration (nominal or taught)",
    )
    parser.add_argument("--json", action="store_true", help="print JSON")
    add_config_option(parser)


def run(args: argparse.Namespace) -> int:
    config = config_from(args)
    spec = config.tray.tray_spec(args.spec)
    if args.teach and args.station:
        raise UserError("give --teach or --station, not both")
    frame = None
    if args.teach:
        p11, p1n, pm1 = (parse_point(t, f"--teach point {i + 1}") for i, t in enumerate(args.teach))
        frame = TrayFrame.taught(spec, p11, p1n, pm1)
    elif args.station:
        frame = getattr(config, args.station).frame(spec, config.tray)
    cells = []
    for cell in spec.cells():
        x_mm, y_mm = spec.centre_mm(cell.row, cell.col)
        entry = {"row": cell.row, "col": cell.col, "index": cell.index, "x_mm": x_mm, "y_mm": y_mm}
        if frame is not None:
            entry["machine_x_mm"], entry["machine_y_mm"] = frame.machine_xy(cell.row, cell.col)
        cells.append(entry)
    tray = spec.to_dict()
    if frame is not None:
        tray["rotation_deg"] = frame.rotation_deg
        tray["shear_deg"] = frame.shear_deg
    if args.json:
        print(json.dumps({"tray": tray, "cells": cells}, indent=1))
        return 0
    print(
        f"tray {spec.name}: {spec.rows} rows x {spec.cols} cols, pitch {spec.pitch_x_mm:.2f} x {spec.pitch_y_mm:.2f} mm, "
        f"cell top {spec.cell_top_x_mm:.1f} x {spec.cell_top_y_mm:.1f} mm, depth {spec.depth_mm:g} mm"
    )
    if frame is not None:
        print(f"machine frame: rotation {frame.rotation_deg:.3f} deg, shear {frame.shear_deg:.3f} deg")
    header = f"{'row':>4} {'col':>4} {'index':>5} {'x_mm':>9} {'y_mm':>9}"
    print(header + (f" {'machine_x_mm':>13} {'machine_y_mm':>13}" if frame else ""))
    for entry in cells:
        line = f"{entry['row']:>4} {entry['col']:>4} {entry['index']:>5} {entry['x_mm']:>9.3f} {entry['y_mm']:>9.3f}"
        if frame is not None:
            line += f" {entry['machine_x_mm']:>13.3f} {entry['machine_y_mm']:>13.3f}"
        print(line)
    return 0
