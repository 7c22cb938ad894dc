"""Bench scene renderer: seeded, realistic top-view photographs of plug trays with per-cell truth.

Used to train and test the classifier and as the emulator's bench camera; imports only core.

    from scene import CellTruth, SceneParams, RenderedScene, random_truth, render_tray
"""

from scene.params import SceneError, SceneParams, random_params
from scene.render import RenderedScene, render_tray
from scene.truth import (
    CLASSES,
    HEALTHY_AREA_FRACTION,
    HEALTHY_MIN_AREA_FRACTION,
    LATE_WEAK_DAYS,
    SPROUTS_PER_MM2,
    WEAK_AREA_FRACTION,
    WEAK_MAX_AREA_FRACTION,
    CellTruth,
    TruthOptions,
    random_truth,
)

__all__ = [
    "CLASSES",
    "HEALTHY_AREA_FRACTION",
    "HEALTHY_MIN_AREA_FRACTION",
    "LATE_WEAK_DAYS",
    "SPROUTS_PER_MM2",
    "WEAK_AREA_FRACTION",
    "WEAK_MAX_AREA_FRACTION",
    "CellTruth",
    "RenderedScene",
    "SceneError",
    "SceneParams",
    "TruthOptions",
    "random_params",
    "random_truth",
    "render_tray",
]
