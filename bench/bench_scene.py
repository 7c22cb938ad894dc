"""Bench scene render time on one core: the data set builder and the bench camera render many trays.

Figures: median wall time per tray (ms, OpenCV on one thread) for 50- and 200-cell trays at the
default 2548 px across the tray, and a 50-cell tray at 1024 px.
"""

from __future__ import annotations

import statistics
import time

import cv2
import numpy as np

from core.tray import parse_tray_spec
from scene import SceneParams, random_truth, render_tray

CASES = (("50", 2548.0), ("200", 2548.0), ("50", 1024.0))


def _time_render(spec, truth, params, seed: int, repeats: int) -> float:
    times = []
    for r in range(repeats):
        started = time.perf_counter()
        render_tray(spec, truth, params, seed=seed + r)
        times.append(time.perf_counter() - started)
    return statistics.median(times) * 1000


def run(quick: bool = False) -> dict:
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        figures: dict = {"opencv_threads": 1}
        repeats = 1 if quick else 5
        for holes, tray_px in CASES:
            spec = parse_tray_spec(holes)
            truth = random_truth(spec, np.random.default_rng(1))
            params = SceneParams(tray_px=tray_px)
            render_tray(spec, truth, params, seed=0)  # warm caches and imports
            key = f"tray_{holes}_{int(tray_px)}px_ms"
            figures[key] = round(_time_render(spec, truth, params, 1, repeats), 1)
        spec = parse_tray_spec("50")
        scene = render_tray(spec, random_truth(spec, np.random.default_rng(1)), SceneParams(), seed=0)
        figures["image_50_px"] = f"{scene.image.shape[1]}x{scene.image.shape[0]}"
        return figures
    finally:
        cv2.setNumThreads(threads)
