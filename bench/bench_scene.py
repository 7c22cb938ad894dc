"""Bench scene render time on one core: the data set builder and the bench camera render many trays.

Figures per case (50- and 200-cell trays at the default 2548 px across the tray, a 50-cell tray at
1024 px), OpenCV on one thread: the median wall time and the least CPU time of the repeats (on a
shared machine the CPU time is what one free core would take; the wall time includes waiting).
"""

from __future__ import annotations

import statistics
import time

import cv2
import numpy as np

from core.tray import parse_tray_spec
from scene import SceneParams, random_truth, render_tray

CASES = (("50", 2548.0), ("200", 2548.0), ("50", 1024.0))


def _time_render(spec, truth, params, seed: int, repeats: int) -> tuple[float, float]:
    walls, cpus = [], []
    for r in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        render_tray(spec, truth, params, seed=seed + r)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return statistics.median(walls) * 1000, min(cpus) * 1000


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
            wall_ms, cpu_ms = _time_render(spec, truth, params, 1, repeats)
            figures[f"tray_{holes}_{int(tray_px)}px_wall_ms"] = round(wall_ms, 1)
            figures[f"tray_{holes}_{int(tray_px)}px_cpu_ms"] = round(cpu_ms, 1)
        spec = parse_tray_spec("50")
        scene = render_tray(spec, random_truth(spec, np.random.default_rng(1)), SceneParams(), seed=0)
        figures["image_50_px"] = f"{scene.image.shape[1]}x{scene.image.shape[0]}"
        return figures
    finally:
        cv2.setNumThreads(threads)
