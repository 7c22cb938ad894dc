"""Acceptance on rendered trays (issue 3): `auto` finds the tray and its grid, the threshold method
the classes, on 20 trays per preset, turned and tilted by up to 8 degrees, some cut by the border.

The scenes come from `scene` (the bench renderer) with its standard look (lighting gradient,
vignetting, blur, sensor noise, JPEG), white foam on a grey belt and black plastic on a black
one, at a size that keeps the smallest weak seedling a few pixels across. Ground truth: the
renderer's cell centres in the photograph, its classes, and which cells a neighbour's leaf
crosses into (left out of the accuracy, as the issue says).
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from core.errors import UserError
from core.tray import parse_tray_spec

TRAYS_PER_PRESET = 20
# a 200-cell tray's smallest weak seedling (0.3 % of a 26 mm pitch, 2 mm^2) needs the IEEE Access
# camera's own 2548 px across the tray; the larger cells need less
TRAY_PX = {"21": 900.0, "32": 1000.0, "50": 1100.0, "72": 1300.0, "200": 2548.0}
BACKGROUND = {"black_plastic": "belt_black", "white_foam": "belt_grey"}


def _scene_params(rng: np.random.Generator, preset: str, number: int):
    from scene import SceneParams

    material = ("black_plastic", "white_foam")[number % 2]
    return SceneParams(
        material=material,
        background=BACKGROUND[material],
        tray_px=TRAY_PX[preset],
        rotation_deg=float(rng.uniform(-8, 8)),
        tilt_x_deg=float(rng.uniform(-6, 6)),
        tilt_y_deg=float(rng.uniform(-6, 6)),
        cut_fraction=float(rng.choice([0.0, 0.0, rng.uniform(0.0, 0.03)])),
        cut_side=str(rng.choice(["left", "right", "top", "bottom"])),
        light_dir_deg=float(rng.uniform(0, 360)),
    )


def _one_tray(job: tuple[str, int]) -> dict:
    """Render one tray and analyse it; only small results travel back from the worker."""
    import cv2

    from classifier.pipeline import analyse_tray
    from scene import random_truth, render_tray

    cv2.setNumThreads(1)
    preset, number = job
    spec = parse_tray_spec(preset)
    rng = np.random.default_rng(31_000 + 1000 * int(preset) + number)
    params = _scene_params(rng, preset, number)
    scene = render_tray(spec, random_truth(spec, rng), params, seed=number)
    result = {"name": f"{preset}-{number} {params.material} rot {params.rotation_deg:.1f}", "error": None}
    try:
        analysis = analyse_tray(scene.image, spec, roi="auto")
    except UserError as exc:
        result["error"] = str(exc)
        return result
    found = np.array([c.centre_px for c in analysis.cells])
    truth = scene.cell_centres_px
    # the pitch in the photograph, near each cell: the distance to its neighbour along the row (or column)
    grid = truth.reshape(spec.rows, spec.cols, 2)
    step = np.linalg.norm(np.diff(grid, axis=1), axis=2) if spec.cols > 1 else np.linalg.norm(np.diff(grid, axis=0), axis=2).T
    pitch = np.concatenate((step, step[:, -1:]), axis=1).ravel()
    result["centre_error_pitch"] = np.linalg.norm(found - truth, axis=1) / pitch
    result["clear"] = ~np.asarray(scene.neighbour_crossing)
    result["right"] = np.array([c.cls == t.cls for c, t in zip(analysis.cells, scene.truth, strict=True)])
    result["wrong"] = [
        f"({c.row},{c.col}) {t.cls} read as {c.cls} ({c.features['leaf_fraction']:.4f} of the cell)"
        for c, t, crossing in zip(analysis.cells, scene.truth, scene.neighbour_crossing, strict=True)
        if c.cls != t.cls and not crossing
    ]
    return result


@pytest.fixture(scope="module")
def analysed() -> dict[str, list[dict]]:
    jobs = [(preset, number) for preset in TRAY_PX for number in range(TRAYS_PER_PRESET)]
    # spawned, not forked: other tests leave threads behind (HTTP servers, an abandoned camera
    # read), and a fork of a threaded process can deadlock in the child
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        results = list(pool.map(_one_tray, jobs, chunksize=4))
    by_preset: dict[str, list[dict]] = {preset: [] for preset in TRAY_PX}
    for (preset, _), result in zip(jobs, results, strict=True):
        by_preset[preset].append(result)
    return by_preset


@pytest.mark.slow
@pytest.mark.parametrize("preset", list(TRAY_PX))
def test_auto_finds_every_tray_and_every_cell_within_a_tenth_of_the_pitch(analysed, preset):
    results = analysed[preset]
    refused = [f"{r['name']}: {r['error']}" for r in results if r["error"]]
    assert not refused, refused
    far = [f"{r['name']}: {r['centre_error_pitch'].max():.3f} pitch" for r in results if r["centre_error_pitch"].max() > 0.10]
    assert not far, far


@pytest.mark.slow
@pytest.mark.parametrize("preset", list(TRAY_PX))
def test_threshold_method_gets_99_percent_of_the_clear_cells(analysed, preset):
    results = [r for r in analysed[preset] if not r["error"]]
    right = sum(int(r["right"][r["clear"]].sum()) for r in results)
    clear = sum(int(r["clear"].sum()) for r in results)
    wrong = [f"{r['name']}: {w}" for r in results for w in r["wrong"]]
    assert clear > 0.8 * TRAYS_PER_PRESET * parse_tray_spec(preset).cell_count
    assert right / clear >= 0.99, f"{right}/{clear} right; wrong: {wrong[:12]}"
