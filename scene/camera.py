"""Where the tray lands in the photograph: a pinhole camera over the tray plane, as one homography.

Everything is drawn in the rectified top view (the canvas: tray millimetres times px_per_mm) and
warped once into the image, so ground truth is exact: the tray corners and cell centres are the
same homography applied to tray millimetres. Pixel centres sit at integer coordinates (OpenCV);
canvas pixel (i, j) covers tray millimetres [i, i+1) / px_per_mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.tray import TraySpec
from scene.params import SceneParams


@dataclass(frozen=True)
class View:
    tray_to_image: np.ndarray  # 3x3, tray mm -> image px
    canvas_to_image: np.ndarray  # 3x3, canvas px -> image px
    image_size: tuple[int, int]  # (width, height)
    canvas_size: tuple[int, int]  # (width, height)
    px_per_mm: float  # the canvas (rectified) scale
    tray_mm: tuple[float, float]  # outer size

    def corners_px(self) -> np.ndarray:
        """Outer corners TL, TR, BR, BL in image pixels."""
        w, h = self.tray_mm
        return self.project([(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)])

    def project(self, points_mm) -> np.ndarray:
        """Tray millimetres (N x 2) to image pixels (N x 2)."""
        return apply_homography(self.tray_to_image, points_mm)


def apply_homography(matrix: np.ndarray, points) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    homogeneous = np.hstack([pts, np.ones((len(pts), 1))]) @ matrix.T
    return homogeneous[:, :2] / homogeneous[:, 2:3]


def canvas_to_tray(px_per_mm: float) -> np.ndarray:
    return np.array([[1 / px_per_mm, 0, 0.5 / px_per_mm], [0, 1 / px_per_mm, 0.5 / px_per_mm], [0, 0, 1.0]])


def make_view(spec: TraySpec, params: SceneParams) -> View:
    width_mm, height_mm = spec.outer_x_mm, spec.outer_y_mm
    scale = params.tray_px / width_mm
    distance_mm = width_mm / (2 * math.tan(math.radians(params.fov_deg) / 2))
    rotation = _rot_z(params.rotation_deg) @ _rot_x(params.tilt_y_deg) @ _rot_y(params.tilt_x_deg)
    centre = np.array([[1, 0, -width_mm / 2], [0, 1, -height_mm / 2], [0, 0, 1.0]])
    extrinsic = np.column_stack([rotation[:, 0], rotation[:, 1], [0.0, 0.0, distance_mm]])
    focal = scale * distance_mm
    camera = np.diag([focal, focal, 1.0]) @ extrinsic @ centre

    corners = apply_homography(camera, [(0, 0), (width_mm, 0), (width_mm, height_mm), (0, height_mm)])
    low, high = corners.min(axis=0), corners.max(axis=0)
    extent = high - low
    if params.image_size is None:
        margin = params.margin_frac * extent[0]
        image_w, image_h = (int(math.ceil(v + 2 * margin)) for v in extent)
    else:
        image_w, image_h = params.image_size
    # Place the tray's bounding box centred (plus the offset), then push it past the cut side.
    shift = np.array([(image_w - 1) / 2, (image_h - 1) / 2]) + np.asarray(params.offset_px) - (low + high) / 2
    if params.cut_fraction > 0:
        cut_px = params.cut_fraction * extent
        if params.cut_side == "left":
            shift[0] = -cut_px[0] - low[0]
        elif params.cut_side == "right":
            shift[0] = (image_w - 1) + cut_px[0] - high[0]
        elif params.cut_side == "top":
            shift[1] = -cut_px[1] - low[1]
        else:
            shift[1] = (image_h - 1) + cut_px[1] - high[1]
    place = np.array([[1, 0, shift[0]], [0, 1, shift[1]], [0, 0, 1.0]])
    tray_to_image = place @ camera
    tray_to_image = tray_to_image / tray_to_image[2, 2]
    canvas_size = (int(math.ceil(width_mm * scale)), int(math.ceil(height_mm * scale)))
    return View(
        tray_to_image=tray_to_image,
        canvas_to_image=tray_to_image @ canvas_to_tray(scale),
        image_size=(int(image_w), int(image_h)),
        canvas_size=canvas_size,
        px_per_mm=scale,
        tray_mm=(width_mm, height_mm),
    )


def _rot_x(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rot_z(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
