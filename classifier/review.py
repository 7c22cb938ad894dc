"""Whether a tray's classes can be acted on without a person looking first.

The CNN is trained on rendered trays; on a real tray of a look it never saw it can be wrong
everywhere at once and still sound sure. The host must not cull such a tray blindly, so the
analysis carries a verdict built from signals that need no truth (CNN/evidence disagreement,
low confidence, unusual class shares, out-of-distribution features, a grid taken on trust).
"""

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Mapping
from dataclasses import dataclass, field
from itertools import accumulate

from classifier.evidence import LARGE_PLANT_WORDS
from classifier.features import RED_LEAF_HUES
from classifier.white_balance import NO_CORRECTION, CastCorrection


@dataclass(frozen=True)
class TrayReview:
    needed: bool
    reason: str = ""  # one sentence for the operator; empty when no review is needed
    figures: Mapping[str, float] = field(default_factory=dict)  # the signals the verdict was drawn from

    def to_dict(self) -> dict:
        return {"needed": self.needed, "reason": self.reason,
                **{k: round(v, 4) if isinstance(v, float) else v for k, v in self.figures.items()}}


NO_REVIEW = TrayReview(needed=False)


# The thresholds, set on rendered shifts (docs/vision.md, "Tray review"): standard rendered trays
# (the training recipe's looks) against rendered trays of looks the CNN never saw; never on real
# photographs. A tray needs review when any one signal passes its threshold.
DISAGREEMENT_SHARE_MAX = 0.05  # cells where classifier and measured leaf would act differently
EVIDENCE_DOUBT_SHARE_MAX = 0.3  # cells whose class the evidence changed or doubts at all
LOW_CONFIDENCE = 0.6  # the host's default cull.confidence_min
LOW_CONFIDENCE_SHARE_MAX = 0.10
LARGE_WEAK_SHARE_MAX = 0.05  # rendered: 0..1.4 % a tray on every look; 14 % with every hue turned 12 towards yellow
# rendered (a 200 / 128 / 72-cell tray, its region given as a box): exact, 3 % loose or tight 0-8 %; 8 % too large or
# moved 2-4 % 33-100 %, most of those cells wrong (wall contrast 2.2-2.9); the real trays of shared/data/real 0 % (checked
# after); counted only where the walls do not fit clearly (classifier.pipeline._pushed_share)
GRID_PUSHED_SHARE_MAX = 0.25
# A clear fit may still have moved cells far from the region's even grid: a region a cell or more off the tray, or cut
# inside it, whose walls are found one cell along (a rendered 200-cell tray with the picture cut 3 % inside it, `--roi
# full`: wall contrast 6.1, cells moved up to 1.67 pitch, 30 % of them wrong and nothing said). Largest move (in pitches)
# of right regions: rendered, the true outline of 8 presets x 4 trays turned up to 8 degrees and tilted 6, 0.11 (auto
# 0.02); real, the labelled boxes of shared/data/real and the same 3 % tight, 3 % loose or 5 % to the side, 0.31.
GRID_MOVED_PITCH_MAX = 0.5
# `auto` fits the tray inside the object that stands out from the background; where a share of that object lies outside
# the tray fitted in it, the object is more than this tray (two flats side by side, or a tray spec that is not this
# tray's) and the fit may have taken the wrong rows: the whole real photographs of shared/data/real (a 1x5 strip above
# a 3x5 flat) 0.13-0.44 for the trays asked, where 4 trays had 1-5 clear cells wrong and nothing said; rendered trays
# (5 presets x 8, turned, tilted, cut by the picture's edge up to 3 %) at most 0.056.
FOUND_OUTSIDE_SHARE_MAX = 0.10
# The region's proportions against the tray spec's (its sides' mean lengths in the picture, across over along, over
# outer_x_mm / outer_y_mm): a 200-cell tray's 10 x 20 grid fitted into half of another tray beside it (bench
# side_by_side) is 0.5 of the spec's, half its cells wrong and nothing said; a tray seen from above keeps its proportions,
# and a slant of 15 degrees changes them by 3.4 % (rendered auto: 0.978-1.011; real labelled regions 1.00; an upright
# box round a real 1x5 strip turned 5 degrees is 0.7, held). Outside 1 / 1.25 .. 1.25 the region is not this tray.
REGION_PROPORTION_OFF_MAX = 1.25
# A region may reach past the picture's edge (a tray cut by it, a box drawn beyond it): a cell with more than this share
# of its opening outside the picture is classified on what shows, but unsure (an off-centre weak seedling may lie in the
# part not seen; classifier.pipeline), and the tray is held: no machine should cull or keep a cell it has not seen.
# Measured on rendered trays cut by the image edge (bench/bench_picture_edge.py): the cull decision is as right as for
# whole cells up to 20 % outside (100 % of 208 cells), 98.9 % at 20-30 %, 93.5 % at 30-40 %, 59 % at 50-70 %.
OUTSIDE_SHARE_MAX = 0.2
EMPTY_SHARE_MAX = 0.5  # a sown tray is mostly planted; the recipe's own worst is 0.6 unqualified, half of them weak
# Leaf colour of the tray (median over its leafy cells of each cell's mean leaf colour, weighted by the cell's leaf area)
# inside the rendered range: OpenCV hue and saturation as the pipeline measures them on rendered trays of every
# leaf-colour look (scene/looks.py, pale yellow-green to glaucous blue-green, under casts, haze and the lens: hue 29..95,
# saturation down to 62 over 36 trays, unweighted; weighted, 72 trays of every look: hue 23..96, 5 under 26, saturation
# 44 on one glaucous tray, else 63 and up), with a small margin.
LEAF_HUE_RANGE = (26.0, 98.0)
LEAF_SATURATION_MIN = 60.0
# Red and purple leaf (the evidence rule's chroma look, RED_LEAF_HUES) is no colour the CNN was trained on. A tray
# half red seedlings, half grey-green ones reads as a median colour no leaf has (rendered: red trays of seed 9400,
# hue 76 and saturation 68, inside the box), so more than this share of the tray's leaf area in red or purple cells
# says so on its own. On 12 rendered sets of the trained colours no tray passed it (none held more than before).
RED_LEAF_SHARE_MAX = 0.1
# The cell pitch in the photograph: the renderer draws 48..420 px; a smaller cell has lost detail the
# CNN relies on, a larger one is only shrunk further to the CNN's input, so the bound above is twice
# the rendered one (the real photographs' 440-470 px cells are classified right).
CELL_PX_RANGE = (48.0, 840.0)


def review_tray(cells, *, method: str, grid_mode: str, grid_reason: str, cell_px: float, region_doubt: str = "",
                grid_pushed_share: float = 0.0, grid_moved_pitch: float = 0.0,
                found_outside_share: float = 0.0, region_proportion: float = 1.0,
                cast: CastCorrection = NO_CORRECTION) -> TrayReview:
    """The verdict for one analysed tray (`cells`: its CellAnalysis list), from signals that need no truth."""
    count = max(1, len(cells))
    cells_outside = sum(1 for c in cells if c.outside_share > OUTSIDE_SHARE_MAX)
    cells = [c for c in cells if c.outside_share <= OUTSIDE_SHARE_MAX]  # the signals below are of what the picture shows
    features = [c.features for c in cells]
    hue, saturation, leafy = tray_leaf_colour(features)
    figures = {
        # cells where the classifier and the measured leaf would act differently: a seedling the
        # classifier called empty kept by its leaf, or a kept (healthy) cell with no leaf in it
        "disagreement_share": sum(1 for c in cells if c.cls == "healthy" and (c.overruled or c.doubt)) / count,
        # every cell whose class the evidence changed or doubts (most only culled as weak, not empty)
        "evidence_doubt_share": sum(1 for c in cells if c.doubt or c.overruled) / count,
        # the classifier unsure of itself (cells the evidence doubts are counted above)
        "low_confidence_share": sum(1 for c in cells if c.confidence < LOW_CONFIDENCE and not c.doubt) / count,
        # called weak by the cnn, yet the measured plant is several times the healthy standard (classifier.evidence:
        # weak, unsure on the trained leaf colours, healthy, unsure beyond them; the threshold method doubts weak moss)
        "large_weak_share": (sum(1 for c in cells if LARGE_PLANT_WORDS in c.doubt) / count if method == "cnn" else 0.0),
        "empty_share": sum(1 for c in cells if c.cls == "empty") / count,
        "leaf_hue": hue,
        "leaf_saturation": saturation,
        "red_leaf_share": round(red_leaf_share(features), 3),
        "cell_px": cell_px,
        # cells the grid fit moved to the edge of its reach: the region is off by more than the fit can mend
        "grid_pushed_share": grid_pushed_share,
        # the farthest the grid fit moved a cell from the region's even grid, in pitches
        "grid_moved_pitch": round(grid_moved_pitch, 3),
        # auto: the share of the object found that lies outside the tray fitted in it
        "found_outside_share": round(found_outside_share, 3),
        # cells partly outside the picture (the region reaches past its edge): classified on what shows, unsure
        "cells_outside_picture": cells_outside,
        # the region's proportions over the tray spec's (1: as the spec says)
        "region_proportion": round(region_proportion, 3),
        # the picture's light, green over the channels' mean (classifier.white_balance: below 0.8 it was corrected)
        "light_green": round(cast.light_bgr[1], 3),
    }
    reasons = [region_doubt] if region_doubt else []  # the cells may be a pitch out (classifier.given_region)
    if cast.applied:
        reasons.append(cast.words())
    if grid_mode != "fitted":
        reasons.append(grid_reason or "the cells are a nominal grid, not found on the tray")
    if cells_outside:
        reasons.append(f"{cells_outside} cell{'s' if cells_outside > 1 else ''} lie partly outside the picture (the region "
                       "reaches past its edge): classified on what shows, unsure; check them on the tray")
    if grid_pushed_share > GRID_PUSHED_SHARE_MAX:
        reasons.append(f"the grid fit moved {grid_pushed_share:.0%} of the cells as far as it may: the region is off by more "
                       "than the fit can mend and the cells may be on their neighbours' walls; check the region")
    if grid_moved_pitch > GRID_MOVED_PITCH_MAX:
        reasons.append(f"the grid fit moved cells up to {grid_moved_pitch:.1f} pitch from the region's even grid: the region "
                       "may be a cell or more off the tray (or cut inside it) and a cell taken for its neighbour; check the region")
    if found_outside_share > FOUND_OUTSIDE_SHARE_MAX:
        reasons.append(f"{found_outside_share:.0%} of the object auto found lies outside the tray fitted in it (another tray "
                       "beside it, or a tray spec that is not this tray's?): the cells may be a row or column off; check the region")
    if not 1 / REGION_PROPORTION_OFF_MAX <= region_proportion <= REGION_PROPORTION_OFF_MAX:
        reasons.append(f"the region's proportions are {region_proportion:.2f} of the tray spec's (another tray, or part of one, "
                       "taken for this one, or a tray spec that is not this tray's?): the cells may not be this tray's; "
                       "check the region and the spec")
    if figures["disagreement_share"] > DISAGREEMENT_SHARE_MAX:
        reasons.append(f"the measured leaf disagrees with the {method} class on {figures['disagreement_share']:.0%} of the cells "
                       "(a seedling called empty, or a kept cell with no leaf)")
    if figures["evidence_doubt_share"] > EVIDENCE_DOUBT_SHARE_MAX:
        reasons.append(f"the measured leaf puts the {method} class in doubt on {figures['evidence_doubt_share']:.0%} of the cells")
    if figures["low_confidence_share"] > LOW_CONFIDENCE_SHARE_MAX:
        reasons.append(f"{figures['low_confidence_share']:.0%} of the cells are classified below {LOW_CONFIDENCE:g} confidence")
    if figures["large_weak_share"] > LARGE_WEAK_SHARE_MAX:
        reasons.append(f"{figures['large_weak_share']:.0%} of the cells are called weak by the CNN though each holds a plant "
                       "several times the healthy leaf area (a leaf colour the classifier reads as weak?)")
    if figures["empty_share"] > EMPTY_SHARE_MAX:
        reasons.append(f"{figures['empty_share']:.0%} of the cells are empty, unusual for a sown tray")
    if leafy and not hue_in_range(hue):
        reasons.append(f"the leaves' hue {hue:.0f} is outside the rendered training range {LEAF_HUE_RANGE[0]:g}..{LEAF_HUE_RANGE[1]:g}")
    if figures["red_leaf_share"] > RED_LEAF_SHARE_MAX:
        reasons.append(f"{figures['red_leaf_share']:.0%} of the leaf area is red or purple, a leaf colour the CNN was not "
                       "trained on")
    if leafy and saturation < LEAF_SATURATION_MIN:
        reasons.append(f"the leaves are paler (saturation {saturation:.0f}) than any rendered training tray's ({LEAF_SATURATION_MIN:g})")
    if not CELL_PX_RANGE[0] <= cell_px <= CELL_PX_RANGE[1]:
        reasons.append(f"cells {cell_px:.0f} px across, outside the {CELL_PX_RANGE[0]:g}..{CELL_PX_RANGE[1]:g} px the CNN holds for")
    figures["leafy_cells"] = leafy
    if not reasons:
        return TrayReview(needed=False, figures=figures)
    return TrayReview(needed=True, reason="; ".join(reasons), figures=figures)


def tray_leaf_colour(features) -> tuple[float, float, int]:
    """The tray's leaf colour: the medians of its leafy cells' mean leaf hue and saturation, each cell weighted by its
    leaf area, and how many leafy cells there are (`features`: the cells' feature dicts). Weighted, the colour is that
    of most of the tray's leaf: the green specks of moss, algae or a neighbour's leaf tip in many empty cells do not
    outvote the seedlings (rendered teal trays read as green by the cells' plain median, docs/vision.md).

    Hue is a circle: the magenta to red of red and purple leaves (RED_LEAF_HUES, 125..179) lies next to the red and
    yellow end (0..30), not beyond teal. So the median is taken with those hues below 0 (hue - 180): a tray of red
    leaves among green moss reads as red or green, never as the blue-green between them (rendered, a red tray of seed
    9400 read hue 97, inside the trained range). The hue returned is back on 0..180."""
    leafy = _leafy(features)
    weights = [f["leaf_area_px"] for f in leafy]
    hues = [hue - 180.0 if hue >= RED_LEAF_HUES[0] else hue for hue in (f["leaf_hue"] for f in leafy)]
    return (_weighted_median(hues, weights) % 180.0,
            _weighted_median([f["leaf_saturation"] for f in leafy], weights), len(leafy))


def _leafy(features) -> list:
    return [f for f in features if f.get("leaf_area_px", 0) > 0 and f.get("leaf_value", 0) > 0]


def hue_in_range(hue: float) -> bool:
    return LEAF_HUE_RANGE[0] <= hue <= LEAF_HUE_RANGE[1]


def red_leaf_share(features) -> float:
    """The share of the tray's leaf area in cells whose leaf is red or purple (0 with no leaf)."""
    leafy = _leafy(features)
    total = sum(f["leaf_area_px"] for f in leafy)
    return sum(f["leaf_area_px"] for f in leafy if f["leaf_hue"] >= RED_LEAF_HUES[0]) / total if total else 0.0


def leaf_colour_trained(features) -> bool:
    """Whether the tray's leaves lie in the rendered training range of colours (no leafy cell: nothing says they do not)."""
    hue, saturation, leafy = tray_leaf_colour(features)
    return not leafy or (hue_in_range(hue) and saturation >= LEAF_SATURATION_MIN
                         and red_leaf_share(features) <= RED_LEAF_SHARE_MAX)


def _weighted_median(values: list[float], weights: list[float]) -> float:
    """The value at which half the weight lies below (0 for none)."""
    if not values:
        return 0.0
    ordered = sorted(zip(values, weights, strict=True))
    cumulative = list(accumulate(weight for _, weight in ordered))
    return ordered[bisect_left(cumulative, cumulative[-1] / 2.0)][0]
