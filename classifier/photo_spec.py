"""The tray spec a photograph is classified on when it may not show the machine's own tray.

The machine's trays are the configured size (`tray.outer_x_mm` x `outer_y_mm`, `tray.rim_mm`), and a preset hole
count is a standard plug tray of that size. A photograph of another grid (five pots in a row, a 3x6 flat of
pots) has no size anyone told us, and taking the configured tray's would warp its cells to that tray's aspect: five
square pots boxed in a region 5.4 times as wide as it is high would become cells 2.6 times as tall as they are wide,
and the CNN would see every seedling squashed. So a grid that is neither a preset nor the configured one, with no size
given, is classified on the region's own aspect with no rim (`spec_for_box`): the given box or corners, the whole
picture for "full", square cells where the pipeline finds the tray.
"""

from __future__ import annotations

import dataclasses

from classifier.roi import mean_sides_px
from core.tray import TraySpec, parse_tray_spec


def spec_for_box(rows: int, cols: int, roi_box: tuple[float, ...] | None, pitch_mm: float = 50.0, name: str = "") -> TraySpec:
    """A rim-less spec whose aspect matches the region around the cell grid (photos of unknown trays): an axis-aligned
    box x0,y0,x1,y1, or four corners TL TR BR BL (a tray turned or seen at a slant: the mean of opposite sides);
    None (the region found by the pipeline): square cells."""
    if roi_box is None:
        width_px, height_px = float(cols), float(rows)
    elif len(roi_box) == 8:
        width_px, height_px = mean_sides_px(roi_box)
    else:
        x0, y0, x1, y1 = roi_box
        width_px, height_px = x1 - x0, y1 - y0
    # a float whatever the box was given in (numpy's float32 is no Python float, and the spec checks its type)
    pitch_y_mm = float(pitch_mm * (height_px / rows) / (width_px / cols))
    return TraySpec.grid(rows, cols, outer_x_mm=cols * pitch_mm, outer_y_mm=rows * pitch_y_mm, rim_mm=0.0, name=name)


def picture_spec(text: str | None, tray, roi, *, image_shape: tuple[int, ...] | None = None,
                 outer_mm: tuple[float, float] | None = None, rim_mm: float | None = None) -> TraySpec:
    """The spec to classify a picture of the tray `text` (None: the configured `tray.spec`) on; `tray`: the
    configuration's TrayConfig; `roi` as classifier.roi.parse_roi takes it; `image_shape`: the picture's, for "full";
    `outer_mm`: a size given by the user, which always wins; `rim_mm`: the user's rim, for a tray of known size (one
    classified on its region's aspect has none: the region is taken as the cell grid)."""
    from classifier.roi import parse_roi

    base = parse_tray_spec(text or tray.spec)
    configured = parse_tray_spec(tray.spec)
    rim = tray.rim_mm if rim_mm is None else rim_mm
    custom = base.name == f"{base.rows}x{base.cols}"  # parse_tray_spec names a grid of a preset by its hole count
    if outer_mm is None and (not custom or (base.rows, base.cols) == (configured.rows, configured.cols)):
        outer_mm = (tray.outer_x_mm, tray.outer_y_mm)
    if outer_mm is not None:  # the configured tray's spec, of the size and rim given
        return dataclasses.replace(tray, outer_x_mm=outer_mm[0], outer_y_mm=outer_mm[1], rim_mm=rim).tray_spec(text)
    request = parse_roi(roi)
    box: tuple[float, ...] | None = None
    if request.corners is not None:
        box = tuple(float(v) for v in request.corners.ravel())
    elif request.mode == "full" and image_shape is not None:
        box = (0.0, 0.0, float(image_shape[1]), float(image_shape[0]))
    return spec_for_box(base.rows, base.cols, box, name=base.name)
