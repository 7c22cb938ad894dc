"""The training recipe's trays boxed as people box them (issue 13): whether the cells land on the tray's own, and
where they do not, whether the tray is held for review.

Every figure here is on **rendered** pictures: the recipe's trays (every look: foam, black and grey plastic, stains,
moss, turned up to 8 deg and tilted; seed 5400), each given as the upright box round its outline under the shifts
people make: exact, 3 % loose or tight, 8 % loose, moved 4 % of its width and height, and the picture turned (2.4 deg
with the box moved, 5 deg, -3 deg with the box tight), and `auto` for comparison. The threshold method, so that the
figures are of the region and the grid, not of the CNN. A tray whose cells lie half a pitch or more off the renderer's
centres (`off`) and that is not held (`off_not_held`) is a whole tray culled on the wrong cells; a right tray held
(`right_held`) costs the operator a look, for its region or for its leaves. No real photograph is used.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from bench.bench_labelled_boxes import cells_off_pitch
from bench.bench_real_shifts import turned_picture

SEED = 5400
TRAYS, QUICK_TRAYS = 40, 6
# name: (grow, move, turn_deg) of the box round the tray's outline (grow and move as shares of its size)
SHIFTS = {
    "exact": (0.0, 0.0, 0.0),
    "loose_3pct": (0.03, 0.0, 0.0),
    "tight_3pct": (-0.03, 0.0, 0.0),
    "loose_8pct": (0.08, 0.0, 0.0),
    "moved_4pct": (0.0, 0.04, 0.0),
    "turned_2.4deg_moved_4pct": (0.0, 0.04, 2.4),
    "turned_5deg": (0.0, 0.0, 5.0),
    "turned_-3deg_tight_3pct": (-0.03, 0.0, -3.0),
    "auto": (0.0, 0.0, 0.0),
}


def run(quick: bool = False) -> dict:
    count = QUICK_TRAYS if quick else TRAYS
    with ProcessPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1))) as pool:
        results = [row for rows in pool.map(_tray, range(count)) for row in rows]
    figures = {"rendered": True, "seed": SEED, "trays": count}
    for name in SHIFTS:
        rows = [r for r in results if r["shift"] == name]
        analysed = [r for r in rows if not r["refused"]]
        off = [r for r in analysed if r["off_pitch"] >= 0.5]
        figures[name] = {
            "refused": len(rows) - len(analysed), "off": len(off), "off_not_held": sum(1 for r in off if not r["held"]),
            "right_held": sum(1 for r in analysed if r["off_pitch"] < 0.5 and r["held"]),
            "mean_ms": round(float(np.mean([r["ms"] for r in analysed])), 1) if analysed else None,
        }
    unheld = [r for r in results if r["shift"] != "auto" and not r["refused"] and r["off_pitch"] >= 0.5 and not r["held"]]
    figures["boxes_off_not_held"] = len(unheld)
    figures["boxes_off_not_held_which"] = [f"tray {r['tray']} {r['shift']} ({r['off_pitch']:.2f} pitch)" for r in unheld]
    return figures


def _tray(index: int) -> list[dict]:
    """Every shift of one recipe tray, analysed."""
    from classifier.cnn.datasets import SceneRecipe, draw_scene
    from classifier.errors import RoiError
    from classifier.pipeline import analyse_tray
    from scene import render_tray

    plan, truth, params, render_seed = draw_scene(SceneRecipe(), index, SEED)
    spec = plan["spec"]
    scene = render_tray(spec, truth, params, seed=render_seed)
    rows = []
    for name, (grow, move, turn_deg) in SHIFTS.items():
        image, outline, centres = _turned(scene.image, np.asarray(scene.tray_corners_px, dtype=np.float64),
                                          np.asarray(scene.cell_centres_px, dtype=np.float64), turn_deg)
        roi = "auto" if name == "auto" else ",".join(f"{v:.1f}" for v in box_round(outline, grow, move))
        started = time.perf_counter()
        try:
            analysis = analyse_tray(image, spec, roi=roi, method="threshold")
        except RoiError:
            rows.append({"tray": index, "shift": name, "refused": True})
            continue
        rows.append({"tray": index, "shift": name, "refused": False, "held": analysis.review.needed,
                     "off_pitch": round(cells_off_pitch(analysis, centres, spec), 3),
                     "ms": 1000 * (time.perf_counter() - started)})
    return rows


def _turned(image: np.ndarray, outline: np.ndarray, centres: np.ndarray, turn_deg: float):
    """The picture turned about its centre (the tray's outline and cell centres with it)."""
    if not turn_deg:
        return image, outline, centres
    turned, matrix = turned_picture(image, turn_deg)
    return turned, outline @ matrix[:, :2].T + matrix[:, 2], centres @ matrix[:, :2].T + matrix[:, 2]


def box_round(outline: np.ndarray, grow: float = 0.0, move: float = 0.0) -> tuple[float, float, float, float]:
    """The upright box x0, y0, x1, y1 round the outline, `grow` of its size larger in all (negative: smaller), moved by
    `move` of its width and height."""
    outline = np.asarray(outline, dtype=np.float64)
    (x0, y0), (x1, y1) = outline.min(axis=0), outline.max(axis=0)
    width, height = x1 - x0, y1 - y0
    dx, dy = grow * width / 2, grow * height / 2
    return (float(x0 - dx + move * width), float(y0 - dy + move * height), float(x1 + dx + move * width),
            float(y1 + dy + move * height))
