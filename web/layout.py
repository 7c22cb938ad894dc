"""The machine seen from above, in machine millimetres, for the live view.

Everything comes from the configuration the host runs with: the strokes, the work-station
and supply trays placed by their station frames (nominal or taught, so a rotated or sheared
tray is drawn as it really lies), the discard box and the park position. The page draws it
once per tray spec and then only moves the head and colours cells.
"""

from __future__ import annotations

from core.config import MachineConfig, StationConfig
from core.tray import TraySpec


def machine_layout(config: MachineConfig, spec_text: str | None = None) -> dict:
    spec = config.tray.tray_spec(spec_text or None)
    axes = config.axes
    discard = config.discard
    return {
        "spec": spec.name,
        "strokes_mm": {"x": axes.x.stroke_mm, "y": axes.y.stroke_mm, "z": axes.z.stroke_mm},
        "park_mm": [axes.park_x_mm, axes.park_y_mm],
        "work": _tray(config.work_station, spec, config),
        "supply": _tray(config.supply, spec, config),
        "discard": {
            "centre_mm": [discard.x_mm, discard.y_mm],
            "size_mm": [discard.size_x_mm, discard.size_y_mm],
        },
        "z_top_mm": config.work_station.z_top_mm,
        "picking_depth_mm": config.pick.picking_depth_mm,
    }


def _tray(station: StationConfig, spec: TraySpec, config: MachineConfig) -> dict:
    frame = station.frame(spec, config.tray)
    # the frame maps tray mm affinely: machine = origin + a * x_tray + b * y_tray
    a = (frame.col_step[0] / spec.pitch_x_mm, frame.col_step[1] / spec.pitch_x_mm)
    b = (frame.row_step[0] / spec.pitch_y_mm, frame.row_step[1] / spec.pitch_y_mm)
    x11, y11 = spec.centre_mm(1, 1)
    origin = (frame.p11[0] - a[0] * x11 - b[0] * y11, frame.p11[1] - a[1] * x11 - b[1] * y11)

    def machine(x_mm: float, y_mm: float) -> list[float]:
        return [round(origin[0] + a[0] * x_mm + b[0] * y_mm, 2), round(origin[1] + a[1] * x_mm + b[1] * y_mm, 2)]

    outline = [machine(0, 0), machine(spec.outer_x_mm, 0), machine(spec.outer_x_mm, spec.outer_y_mm), machine(0, spec.outer_y_mm)]
    half_x, half_y = spec.cell_top_x_mm / 2, spec.cell_top_y_mm / 2
    cells = []
    for cell in spec.cells():
        cx, cy = spec.centre_mm(cell.row, cell.col)
        cells.append([machine(cx - half_x, cy - half_y), machine(cx + half_x, cy - half_y),
                      machine(cx + half_x, cy + half_y), machine(cx - half_x, cy + half_y)])
    return {"rows": spec.rows, "cols": spec.cols, "outline_mm": outline, "cells_mm": cells,
            "first_cell_mm": [round(v, 2) for v in frame.p11]}
