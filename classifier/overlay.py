"""Pictures of a tray analysis for the operator: boxes on the tray and a leaf-area bubble chart.

Colours as in the papers: green for qualified cells, red for those to cull (Fu et al. 2022,
Fig. 8; Liu, Xu & Jiang 2024, Fig. 10). The bubble chart is AgriEngineering 2024's Fig. 10a:
one bubble per cell at its place in the tray, its area proportional to the leaf area, filled
green (qualified) or red (culled), a hollow red circle where no leaf was found.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from classifier.pipeline import TrayAnalysis

GREEN = (40, 180, 40)
RED = (30, 30, 230)
INK = (40, 40, 40)
PAPER = (255, 255, 255)
DEFAULT_CULLED = ("empty", "weak")
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def draw_overlay(analysis: TrayAnalysis, *, culled: tuple[str, ...] = DEFAULT_CULLED, source_bgr: np.ndarray | None = None) -> np.ndarray:
    """Each cell's box with its leaf area (mm^2), on the rectified tray or, given `source_bgr`,
    on the original photograph (boxes mapped back through the perspective warp)."""
    canvas = (source_bgr if source_bgr is not None else analysis.rectified).copy()
    to_source = np.linalg.inv(analysis.homography) if source_bgr is not None else None
    pitch = min(c.box_px[2] - c.box_px[0] for c in analysis.cells)
    thickness = max(1, round(pitch / 60))
    font_scale = max(0.3, pitch / 220)
    for cell in analysis.cells:
        colour = RED if cell.cls in culled else GREEN
        x0, y0, x1, y1 = cell.box_px
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
        if to_source is not None:
            corners = cv2.perspectiveTransform(corners.reshape(-1, 1, 2), to_source).reshape(-1, 2)
        cv2.polylines(canvas, [np.rint(corners).astype(np.int32)], True, colour, thickness, cv2.LINE_AA)
        label = f"{cell.features['leaf_area_mm2']:.0f}"
        origin = corners[0] + np.array([thickness * 3, thickness * 3 + 22 * font_scale])
        _text(canvas, label, origin, font_scale, colour, thickness)
    legend = "leaf area mm^2 | green: qualified, red: " + "/".join(culled)
    _text(canvas, legend, (8, canvas.shape[0] - 10), max(0.4, canvas.shape[1] / 2400), INK, 1, background=True)
    return canvas


def bubble_chart(analysis: TrayAnalysis, *, culled: tuple[str, ...] = DEFAULT_CULLED, cell_px: int = 64) -> np.ndarray:
    """Leaf area per cell as bubbles on the tray's grid, white background, row and column numbers."""
    spec = analysis.spec
    margin_left, margin_top, margin_bottom = 48, 64, 40
    width = margin_left + spec.cols * cell_px + 16
    height = margin_top + spec.rows * cell_px + margin_bottom
    canvas = np.full((height, width, 3), PAPER, dtype=np.uint8)
    areas = np.array([c.features["leaf_area_mm2"] for c in analysis.cells])
    largest = float(areas.max()) if areas.size and areas.max() > 0 else 1.0
    max_radius = 0.46 * cell_px
    font = 0.4
    _text(canvas, f"leaf area per cell, mm^2 (largest {largest:.0f})", (margin_left, 22), 0.5, INK, 1)
    for col in range(1, spec.cols + 1):
        _text(canvas, str(col), (margin_left + (col - 0.5) * cell_px - 6, margin_top - 8), font, INK, 1)
    for row in range(1, spec.rows + 1):
        _text(canvas, str(row), (12, margin_top + (row - 0.5) * cell_px + 5), font, INK, 1)
    cv2.rectangle(canvas, (margin_left, margin_top), (margin_left + spec.cols * cell_px, margin_top + spec.rows * cell_px), (200, 200, 200), 1)
    for cell, area in zip(analysis.cells, areas, strict=True):
        centre = (round(margin_left + (cell.col - 0.5) * cell_px), round(margin_top + (cell.row - 0.5) * cell_px))
        colour = RED if cell.cls in culled else GREEN
        if area <= 0:
            cv2.circle(canvas, centre, max(3, round(0.15 * cell_px)), RED, 2, cv2.LINE_AA)
            continue
        radius = max(2, round(max_radius * math.sqrt(area / largest)))
        cv2.circle(canvas, centre, radius, colour, -1, cv2.LINE_AA)
    legend_y = height - 14
    cv2.circle(canvas, (margin_left + 6, legend_y - 4), 6, GREEN, -1, cv2.LINE_AA)
    _text(canvas, "qualified", (margin_left + 18, legend_y), font, INK, 1)
    cv2.circle(canvas, (margin_left + 110, legend_y - 4), 6, RED, -1, cv2.LINE_AA)
    _text(canvas, "/".join(culled), (margin_left + 122, legend_y), font, INK, 1)
    cv2.circle(canvas, (margin_left + 230, legend_y - 4), 6, RED, 2, cv2.LINE_AA)
    _text(canvas, "no leaf", (margin_left + 242, legend_y), font, INK, 1)
    return canvas


def _text(canvas: np.ndarray, text: str, origin, scale: float, colour, thickness: int, *, background: bool = False) -> None:
    x, y = (round(float(v)) for v in origin)
    if background:
        (w, h), base = cv2.getTextSize(text, _FONT, scale, thickness)
        cv2.rectangle(canvas, (x - 4, y - h - 4), (x + w + 4, y + base + 2), PAPER, -1)
    cv2.putText(canvas, text, (x, y), _FONT, scale, colour, thickness, cv2.LINE_AA)
