"""Whole vision pipeline per tray (region, warp, split, features, classes, evidence, review).

Trays of 50 and 200 cells rendered at the IEEE Access camera's 2548 x 1277 tray image
(`scene`, a seeded black-plastic and a white-foam tray, slightly turned and tilted), analysed
with `roi="auto"` and the threshold method. Target: <= 100 ms per tray on one core (the
AgriEngineering 2024 pipeline took 1.22 s per 72-cell tray). CPU time is given beside wall
time, and the machine's load average before and after: on a shared machine the wall time
includes waiting for the core, the CPU time does not. The minor page faults per tray show
whether freed image memory went back to the OS between trays (each fault costs system time).

Then the product's default end to end on two cores: the shipped CNN (classifier.model_path)
with the evidence rule and the tray review, on the 200-cell trays (target: <= 500 ms per tray).
The process calls `keep_freed_image_memory` first, as the product's entry points do.
"""

from __future__ import annotations

import os
import resource
import statistics
import time

import cv2
import numpy as np

from classifier.memory import keep_freed_image_memory
from classifier.pipeline import analyse_tray
from core.tray import parse_tray_spec
from scene import SceneParams, random_truth, render_tray

IMAGE_SIZE = (2548, 1277)
STAGES = ("region", "warp", "split", "features", "classes", "evidence", "review")
CNN_THREADS = 2


def _scene(preset: str, material: str, seed: int):
    spec = parse_tray_spec(preset)
    truth = random_truth(spec, np.random.default_rng(seed))
    params = SceneParams(
        material=material, tray_px=2380.0, image_size=IMAGE_SIZE, rotation_deg=1.5, tilt_x_deg=2.0, tilt_y_deg=-1.5,
        background="belt_grey",
    )
    return spec, render_tray(spec, truth, params, seed=seed)


def run(quick: bool = False) -> dict:
    keep_freed_image_memory()
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    repeats = 3 if quick else 15
    figures: dict = {"image_px": f"{IMAGE_SIZE[0]}x{IMAGE_SIZE[1]}", "threads": 1, "repeats": repeats,
                     "load_1min_before": round(os.getloadavg()[0], 2)}
    try:
        for preset in ("50", "200"):
            totals, cpus, stages, right, cells, faults = [], [], {s: [] for s in STAGES}, 0, 0, 0
            for number, material in enumerate(("black_plastic", "white_foam")):
                spec, scene = _scene(preset, material, seed=int(preset) + number)
                analyse_tray(scene.image, spec)  # warm-up: first-call allocations
                for _ in range(repeats):
                    faulted = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
                    started, cpu = time.perf_counter(), time.process_time()
                    analysis = analyse_tray(scene.image, spec)
                    totals.append((time.perf_counter() - started) * 1000)
                    cpus.append((time.process_time() - cpu) * 1000)
                    faults += resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faulted
                    for stage in STAGES:
                        stages[stage].append(analysis.timing_ms[stage])
                truth = [t.cls for t in scene.truth]
                right += sum(c.cls == t for c, t in zip(analysis.cells, truth, strict=True))
                cells += len(truth)
            figures[f"tray_{preset}_ms_median"] = round(statistics.median(totals), 1)
            figures[f"tray_{preset}_ms_min"] = round(min(totals), 1)
            figures[f"tray_{preset}_cpu_ms_median"] = round(statistics.median(cpus), 1)
            figures[f"tray_{preset}_cpu_ms_min"] = round(min(cpus), 1)
            figures[f"tray_{preset}_page_faults"] = round(faults / len(totals))
            for stage in STAGES:
                figures[f"tray_{preset}_{stage}_ms"] = round(statistics.median(stages[stage]), 1)
            figures[f"tray_{preset}_cells_right_pct"] = round(100 * right / cells, 1)
        figures.update(_cnn_end_to_end(repeats))
    finally:
        cv2.setNumThreads(threads)
    figures["load_1min_after"] = round(os.getloadavg()[0], 2)
    return figures


def _cnn_end_to_end(repeats: int) -> dict:
    """The 200-cell trays with the default method (the shipped CNN), the evidence rule and the review, on two cores."""
    import torch

    from classifier.pipeline import cnn_classifier
    from core.config import ClassifierConfig

    config = ClassifierConfig()
    torch_threads = torch.get_num_threads()
    cv2.setNumThreads(CNN_THREADS)
    torch.set_num_threads(CNN_THREADS)
    try:
        cnn = cnn_classifier(None, config)
        totals, cpus, stages, right, cells, reviewed = [], [], {s: [] for s in STAGES}, 0, 0, 0
        for number, material in enumerate(("black_plastic", "white_foam")):
            spec, scene = _scene("200", material, seed=200 + number)
            analyse_tray(scene.image, spec, method="cnn", cnn=cnn, config=config)  # warm-up
            for _ in range(repeats):
                started, cpu = time.perf_counter(), time.process_time()
                analysis = analyse_tray(scene.image, spec, method="cnn", cnn=cnn, config=config)
                totals.append((time.perf_counter() - started) * 1000)
                cpus.append((time.process_time() - cpu) * 1000)
                for stage in STAGES:
                    stages[stage].append(analysis.timing_ms[stage])
            truth = [t.cls for t in scene.truth]
            right += sum(c.cls == t for c, t in zip(analysis.cells, truth, strict=True))
            cells += len(truth)
            reviewed += int(analysis.review.needed)
    finally:
        torch.set_num_threads(torch_threads)
    figures = {"cnn_threads": CNN_THREADS, "cnn_200_ms_median": round(statistics.median(totals), 1),
               "cnn_200_ms_max": round(max(totals), 1), "cnn_200_cpu_ms_median": round(statistics.median(cpus), 1),
               "cnn_200_cells_right_pct": round(100 * right / cells, 1), "cnn_200_trays_flagged_for_review": reviewed}
    for stage in STAGES:
        figures[f"cnn_200_{stage}_ms"] = round(statistics.median(stages[stage]), 1)
    return figures
