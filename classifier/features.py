"""Leaf segmentation and per-cell leaf features.

The segmentation is the classical one of the papers: the excess-green grey image 2G-R-B
clipped at 0 (Fu et al., Agronomy 2022, eq. 1; ExG in Liu, Xu & Jiang, AgriEngineering 2024),
a Gaussian blur, Otsu's threshold over the tray (AgriEngineering 2024 chose Otsu over an
adaptive threshold), and a morphological opening that removes specks (5x5 in Agronomy 2022
at 0.36 mm/px, i.e. 1.8 mm; here scaled to the image).

Otsu always splits a histogram in two, even on a tray with no plant at all, where it would
cut the substrate's faint green noise; a floor on the threshold (`leaf_exg_min`) stops that.
Moss and algae are green but dark and fine-grained: below the leaf level, and what the opening
leaves of it is measured as `moss_fraction` rather than counted as leaf.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

_EXG_WEIGHTS = np.array([[-1.0, 2.0, -1.0]], dtype=np.float32)  # B, G, R


@dataclass(frozen=True)
class LeafMask:
    mask: np.ndarray  # uint8, 255 = leaf, rectified size
    exg: np.ndarray  # uint8 blurred excess green
    threshold: float  # the ExG level used (Otsu, or the floor)
    otsu: float  # Otsu's level before the floor


def excess_green(image_bgr: np.ndarray) -> np.ndarray:
    """2G - R - B, saturated to 0..255 (negative values, i.e. not green, become 0)."""
    return cv2.transform(image_bgr, _EXG_WEIGHTS)


def leaf_mask(
    image_bgr: np.ndarray,
    *,
    px_per_mm: float,
    leaf_exg_min: float,
    opening_mm: float,
    region: tuple[int, int, int, int] | None = None,
) -> LeafMask:
    """Leaf pixels of the rectified tray; Otsu's level is taken over `region` (x0, y0, x1, y1:
    the cell grid), so the background beyond the tray does not shift it."""
    exg = cv2.GaussianBlur(excess_green(image_bgr), (5, 5), 0)
    sample = exg if region is None else exg[region[1] : region[3], region[0] : region[2]]
    otsu, _ = cv2.threshold(sample if sample.size else exg, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    threshold = max(float(otsu), float(leaf_exg_min))
    _, mask = cv2.threshold(exg, threshold, 255, cv2.THRESH_BINARY)
    size = opening_kernel_px(px_per_mm, opening_mm)
    if size > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (size, size)))
    return LeafMask(mask, exg, threshold, float(otsu))


def opening_kernel_px(px_per_mm: float, opening_mm: float) -> int:
    """Odd kernel side of `opening_mm` at this scale (at least 3 px, 1 = no opening)."""
    if opening_mm <= 0:
        return 1
    return max(3, int(round(opening_mm * px_per_mm)) | 1)


def cell_features(
    image_bgr: np.ndarray, leaf: LeafMask, box: tuple[int, int, int, int], mm_per_px: float, moss_green_min: float
) -> dict[str, float]:
    """Leaf area (px, mm^2), leaf fraction, largest component, centroid offset from the box
    centre, green on the box border (a neighbour's leaves reaching in) and moss fraction."""
    x0, y0, x1, y1 = box
    mask = leaf.mask[y0:y1, x0:x1]
    height, width = mask.shape
    area_px = height * width
    leaf_px = int(cv2.countNonZero(mask)) if area_px else 0
    largest = 0
    offset_mm = 0.0
    border_leaf = 0
    ring = max(2, round(0.04 * min(height, width)))
    border_px = max(0, 2 * ring * (height + width) - 4 * ring * ring)
    if leaf_px:
        count, _labels, stats, _centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        largest = int(stats[1:, cv2.CC_STAT_AREA].max()) if count > 1 else 0
        moments = cv2.moments(mask, binaryImage=True)
        cx, cy = moments["m10"] / moments["m00"], moments["m01"] / moments["m00"]
        offset_mm = float(np.hypot(cx - width / 2, cy - height / 2) * mm_per_px)
        if border_px:
            border_leaf = (
                cv2.countNonZero(mask[:ring]) + cv2.countNonZero(mask[height - ring :])
                + cv2.countNonZero(mask[ring : height - ring, :ring]) + cv2.countNonZero(mask[ring : height - ring, width - ring :])
            )
    return {
        "leaf_area_px": leaf_px,
        "leaf_area_mm2": leaf_px * mm_per_px * mm_per_px,
        "leaf_fraction": leaf_px / area_px if area_px else 0.0,
        "largest_component_px": largest,
        "centroid_offset_mm": offset_mm,
        "border_green_fraction": border_leaf / border_px if border_px else 0.0,
        "moss_fraction": _moss_px(image_bgr[y0:y1, x0:x1], mask, leaf_px, moss_green_min) / area_px if area_px else 0.0,
        "cell_area_px": area_px,
    }


def _moss_px(crop_bgr: np.ndarray, mask: np.ndarray, leaf_px: int, green_min: float) -> int:
    """Pixels that are green (G above both R and B by `green_min`) but not leaf nor a leaf's rim.

    Excess green alone cannot tell moss from the yellow of perlite specks (2G-R-B is high for
    both); asking G to exceed R as well as B can."""
    blue, green, red = cv2.split(crop_bgr)
    greener = cv2.min(cv2.subtract(green, red), cv2.subtract(green, blue))
    faint = greener >= green_min
    if leaf_px:
        faint &= cv2.dilate(mask, np.ones((5, 5), np.uint8)) == 0
    return int(np.count_nonzero(faint))
