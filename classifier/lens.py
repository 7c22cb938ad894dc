"""Lens correction: undistort every frame by the camera's calibration, and make that calibration from chessboard photos.

The grid fit follows straight walls (classifier.grid: each band's walls on a straight-line trend), so a lens that bends
them more than a little puts corner cells off their openings (`cullreplant bench lens`: rendered 200-cell trays a pitch
off at barrel strength 0.15). A camera fixed over the conveyor is calibrated once, OpenCV's way (a printed chessboard
photographed in a few poses, `calibrateCamera`), and its frames are undistorted where they enter (classifier.sources),
so that everything downstream, the region the operator draws included, sees straight walls.

The calibration holds for the picture size it was made at; a camera giving a smaller or larger frame of the same
proportions is the same lens, so the pinhole matrix is scaled to it. Another proportion is another crop of the sensor,
which the calibration cannot speak for: refused, with both sizes named.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import cv2
import numpy as np
import tomli_w

from classifier.errors import ImageError
from core.config import LensConfig
from core.errors import UserError
from core.typedconfig import ConfigError, build, to_dict

# two sizes of "the same proportions": a frame scaled by the camera's driver rounds each side to whole pixels
_ASPECT_TOLERANCE = 0.01
MIN_BOARD_VIEWS = 3  # OpenCV needs 3 or more views of a planar target to solve focal length and distortion together


class CalibrationError(UserError):
    """No calibration can be made from these pictures; the message says which pictures and why."""


def lens_matrices(lens: LensConfig, width_px: int, height_px: int) -> tuple[np.ndarray, np.ndarray]:
    """The pinhole matrix of `lens` (camera.lens) for a frame of this size, and its distortion coefficients (k1, k2,
    p1, p2, k3), OpenCV's order."""
    if abs(width_px * lens.height_px - height_px * lens.width_px) > _ASPECT_TOLERANCE * lens.width_px * height_px:
        raise ImageError(f"the frame is {width_px}x{height_px} px, but the lens calibration (camera.lens) is for "
                         f"{lens.width_px}x{lens.height_px}, another proportion (another crop of the sensor): "
                         "calibrate at this frame size")
    sx, sy = width_px / lens.width_px, height_px / lens.height_px
    matrix = np.array([[lens.fx_px * sx, 0.0, lens.cx_px * sx], [0.0, lens.fy_px * sy, lens.cy_px * sy], [0.0, 0.0, 1.0]])
    return matrix, np.array([lens.k1, lens.k2, lens.p1, lens.p2, lens.k3])


def lens_table(lens: LensConfig, comment: str = "") -> str:
    """The `[camera.lens]` table of a machine's TOML, after `comment` lines."""
    return "".join(f"# {line}\n" for line in comment.splitlines()) + tomli_w.dumps({"camera": {"lens": to_dict(lens)}})


class Undistorter:
    """Undistorts frames by one lens model; the pixel maps are built once per frame size (a remap is then ~10 ms)."""

    def __init__(self, lens: LensConfig):
        self.lens = lens
        self._maps: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._lock = threading.Lock()

    def __call__(self, image_bgr: np.ndarray) -> np.ndarray:
        height, width = image_bgr.shape[:2]
        with self._lock:
            maps = self._maps.get((width, height))
            if maps is None:
                matrix, coefficients = lens_matrices(self.lens, width, height)
                # the same matrix out as in: the scale at the picture's centre is kept, so mm per pixel there too
                maps = cv2.initUndistortRectifyMap(matrix, coefficients, None, matrix, (width, height), cv2.CV_16SC2)
                self._maps[(width, height)] = maps
        return cv2.remap(image_bgr, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def points(self, points_px, width_px: int, height_px: int) -> np.ndarray:
        """Where points of a distorted frame lie in its undistorted one."""
        matrix, coefficients = lens_matrices(self.lens, width_px, height_px)
        source = np.asarray(points_px, dtype=np.float64).reshape(-1, 1, 2)
        return cv2.undistortPoints(source, matrix, coefficients, P=matrix).reshape(-1, 2)


def undistorter(lens: LensConfig) -> Undistorter | None:
    """The frames' correction for camera.lens; None where it asks for none."""
    return Undistorter(lens) if lens.active else None


# Where the board's corners were seen: the picture in 3 x 3 zones. The distortion is fitted where corners were seen and
# only extrapolated elsewhere, and it grows towards the picture's corners, so a zone no board reached is named.
_ZONES = (("top left", "top", "top right"), ("left", "middle", "right"), ("bottom left", "bottom", "bottom right"))
# A picture whose own reprojection error is this many times the median's is likely blurred, or the board was not flat.
_OUTLIER_FACTOR = 3.0


@dataclass(frozen=True)
class Calibration:
    lens: LensConfig  # as camera.lens takes it, checked as a configuration file's would be
    rms_px: float  # reprojection error over every corner found
    used: tuple[str, ...]  # the pictures the board was found in
    missed: tuple[str, ...]  # and those it was not
    picture_rms_px: tuple[float, ...] = ()  # each used picture's own reprojection error
    unseen_zones: tuple[str, ...] = ()  # parts of the picture (of 3 x 3) where no board corner was seen

    def summary(self) -> str:
        missed = f"; board not found in {len(self.missed)}: {', '.join(self.missed)}" if self.missed else ""
        return (f"lens calibrated on {len(self.used)} pictures of {self.lens.width_px}x{self.lens.height_px} px: "
                f"reprojection error {self.rms_px:.2f} px (RMS), k1 {self.lens.k1:+.4f}{missed}")

    def warnings(self) -> list[str]:
        """What the user should take again, in words (empty when nothing)."""
        out = []
        if self.unseen_zones:
            out.append(f"no board corner was seen in the picture's {', '.join(self.unseen_zones)}: the correction there is "
                       "extrapolated; add pictures with the board there")
        if len(self.picture_rms_px) >= 3:
            typical = float(np.median(self.picture_rms_px))
            for name, error in zip(self.used, self.picture_rms_px, strict=True):
                if error > _OUTLIER_FACTOR * typical and error > 0.5:
                    out.append(f"{name}: reprojection error {error:.2f} px, {error / typical:.0f} x the others' "
                               f"{typical:.2f}: blurred, or the board not flat? leave it out and calibrate again")
        return out


def board_points(inner_corners: tuple[int, int], square_mm: float) -> np.ndarray:
    """The chessboard's inner corners on its own plane, in mm, in OpenCV's corner order."""
    columns, rows = inner_corners
    grid = np.zeros((rows * columns, 3), np.float32)
    grid[:, :2] = np.mgrid[0:columns, 0:rows].T.reshape(-1, 2) * square_mm
    return grid


def calibrate(pictures: dict[str, np.ndarray], inner_corners: tuple[int, int], square_mm: float) -> Calibration:
    """The lens of the camera that took `pictures` (name -> BGR) of a chessboard with `inner_corners` (columns, rows of
    corners where four squares meet) of `square_mm` squares."""
    if not pictures:
        raise CalibrationError("no pictures to calibrate on")
    sizes = {image.shape[1::-1] for image in pictures.values()}
    if len(sizes) > 1:
        raise CalibrationError(f"the pictures differ in size ({', '.join(f'{w}x{h}' for w, h in sorted(sizes))}): take "
                               "them all at the size the camera will give the host")
    (width, height), = sizes
    target = board_points(inner_corners, square_mm)
    found, used, missed = [], [], []
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3)
    for name, image in pictures.items():
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        ok, corners = cv2.findChessboardCorners(grey, inner_corners, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            missed.append(name)
            continue
        found.append(cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), criteria))
        used.append(name)
    if len(found) < MIN_BOARD_VIEWS:
        columns, rows = inner_corners
        raise CalibrationError(
            f"the {columns}x{rows}-corner chessboard was found in {len(found)} of {len(pictures)} pictures "
            f"({', '.join(used) or 'none'}); at least {MIN_BOARD_VIEWS} are needed, in different poses. Not found in: "
            f"{', '.join(missed)}. Check --board: it counts inner corners (a board of 10 x 7 squares has 9 x 6)")
    rms, matrix, coefficients, turns, places = cv2.calibrateCamera([target] * len(found), found, (width, height), None, None)
    picture_rms = tuple(
        float(np.sqrt(np.mean(np.sum((cv2.projectPoints(target, turn, place, matrix, coefficients)[0].reshape(-1, 2)
                                      - seen.reshape(-1, 2)) ** 2, axis=1))))
        for turn, place, seen in zip(turns, places, found, strict=True))
    seen = np.concatenate([corners.reshape(-1, 2) for corners in found])
    zone_x = np.clip((seen[:, 0] * 3 / width).astype(int), 0, 2)
    zone_y = np.clip((seen[:, 1] * 3 / height).astype(int), 0, 2)
    covered = set(zip(zone_y.tolist(), zone_x.tolist(), strict=True))
    unseen = tuple(_ZONES[row][column] for row in range(3) for column in range(3) if (row, column) not in covered)
    k1, k2, p1, p2, k3 = (float(v) for v in coefficients.ravel()[:5])
    fitted = {"width_px": width, "height_px": height, "fx_px": float(matrix[0, 0]), "fy_px": float(matrix[1, 1]),
              "cx_px": float(matrix[0, 2]), "cy_px": float(matrix[1, 2]), "k1": k1, "k2": k2, "k3": k3, "p1": p1, "p2": p2}
    try:
        lens = build(LensConfig, fitted, prefix="camera.lens.")
    except ConfigError as exc:  # a fit outside what the configuration takes: say so, not a table the host refuses
        raise CalibrationError(f"the calibration came out unusable ({exc}): take more pictures, the board flat and sharp, "
                               "in the corners of the picture too") from None
    return Calibration(lens, float(rms), tuple(used), tuple(missed), picture_rms, unseen)
