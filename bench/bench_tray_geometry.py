"""Cell-centre and teach-in throughput: the host and PLC compute machine X/Y for every job."""

from __future__ import annotations

import time

from core.teach import TrayFrame
from core.tray import parse_tray_spec


def run(quick: bool = False) -> dict:
    spec = parse_tray_spec("288")
    frame = TrayFrame.taught(spec, (720.0, 130.0), (1219.0, 140.0), (716.0, 370.0))
    repeats = 20 if quick else 200
    started = time.perf_counter()
    for _ in range(repeats):
        for cell in spec.cells():
            frame.machine_xy(cell.row, cell.col)
    elapsed = time.perf_counter() - started
    return {
        "tray": "288",
        "cells_per_s": round(repeats * spec.cell_count / elapsed),
        "tray_288_us": round(elapsed / repeats * 1e6, 1),
    }
