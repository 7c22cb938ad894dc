"""CNN latency on this machine's CPU: the shipped default model on whole trays, and B0 / B7 for reference.

Each figure is taken with 1 and with 2 torch threads: on the 2 shared cores here two OpenMP
threads stall each other whenever another process runs, so 1 thread is often the faster. The
load average at the start is reported with the figures, and for the trays the process CPU time
beside the wall time: with 1 thread it is what the call takes on an idle machine.

Tray figures are one `CellClassifier.predict` call (resize every crop, one batched forward pass,
softmax), with crops the size a 2548 px tray photograph gives (50 cells: about 230 px, 200
cells: about 115 px). B0@224 and B7@416 are untrained 3-class networks, batch 1, forward only.

End to end (`end_to_end_*`): a rendered 200-cell tray photograph in, `analyse_tray` with the shipped classifier
(shipped.json: looks.pt and default.pt's second opinion on the unsure cells), the evidence rule and the tray
review out, as `cullreplant classify` runs it (target: <= 500 ms on 2 cores). Two trays: the standard look
(white foam, the IEEE Access camera) and a pale yellow-green one of the issue's real failure, whose unsure
cells ask for more second opinions. Wall and process CPU time per tray, with 1 and 2 threads.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch

from classifier.cnn.arch import variant
from classifier.cnn.evaluate import tray_latency_ms
from classifier.cnn.inference import CellClassifier
from classifier.cnn.model import build_model, parameter_count

MODELS = Path(__file__).resolve().parents[1] / "classifier" / "models"
DEFAULT_MODEL = MODELS / "default.pt"
SHIPPED = MODELS / "shipped.json"  # the configured classifier: looks.pt, default.pt's second opinion on unsure cells
TRAY_PX = 2548  # the IEEE Access camera's tray image width


def _crops(cells: int, cols: int, rng: np.random.Generator) -> list[np.ndarray]:
    side = int(TRAY_PX * 0.96 / cols * 0.88)
    return [rng.integers(0, 256, (side, side, 3), dtype=np.uint8) for _ in range(cells)]


def _per_image_ms(name: str, resolution: int, repeats: int) -> tuple[float, int]:
    model = build_model(variant(name, num_classes=3)).eval()
    x = torch.randn(1, 3, resolution, resolution)
    with torch.inference_mode():
        model(x)
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            model(x)
            times.append(time.perf_counter() - started)
    return round(1000 * float(np.median(times)), 1), parameter_count(model)


def run(quick: bool = False) -> dict:
    rng = np.random.default_rng(0)
    figures: dict = {"load_average_1min": round(os.getloadavg()[0], 2)}
    threads = (1, 2)
    if DEFAULT_MODEL.is_file():
        classifier = CellClassifier.load(DEFAULT_MODEL)
        config = classifier.checkpoint.model_config
        figures["default_model"] = f"{config.name} {config.resolution}px cbam={','.join(config.cbam) or 'none'}"
        figures["default_model_params"] = parameter_count(build_model(config))  # before batch-norm folding
        figures["default_model_file_mb"] = round(DEFAULT_MODEL.stat().st_size / 2**20, 2)
        figures["tray_50_target_ms"] = 150
        trays = {50: _crops(50, 10, rng), 200: _crops(200, 20, rng)}
        for n in threads:
            torch.set_num_threads(n)
            for cells, crops in trays.items():
                wall_ms, cpu_ms = tray_latency_ms(classifier, crops, 3 if quick else 10)
                figures[f"tray_{cells}_ms_{n}thread"] = wall_ms
                figures[f"tray_{cells}_cpu_ms_{n}thread"] = cpu_ms
        if SHIPPED.is_file():
            # random crops leave the first member unsure of most cells: the second opinion's worst case
            shipped = CellClassifier.load(SHIPPED)
            for n in threads:
                torch.set_num_threads(n)
                for cells, crops in trays.items():
                    wall_ms, _ = tray_latency_ms(shipped, crops, 3 if quick else 10)
                    figures[f"shipped_tray_{cells}_ms_{n}thread"] = wall_ms
                    figures[f"shipped_tray_{cells}_second_opinions"] = sum(
                        max(p.values()) < shipped.second_opinion_below for _, p in shipped.first.predict(crops))
        figures.update(end_to_end(3 if quick else 10))
    else:
        figures["default_model"] = f"missing: {DEFAULT_MODEL}"
    for n in threads:
        torch.set_num_threads(n)
        figures[f"b0_224_ms_per_image_{n}thread"], figures["b0_params"] = _per_image_ms("b0", 224, 3 if quick else 10)
        figures[f"b7_416_ms_per_image_{n}thread"], figures["b7_params"] = _per_image_ms("b7", 416, 1 if quick else 3)
    return figures


def _end_to_end_trays() -> dict:
    """name -> (spec, image, true corners): the standard-look 200-cell tray and a pale yellow-green one, rendered."""
    from classifier.cnn.datasets import SceneRecipe, draw_scene
    from core.tray import parse_tray_spec
    from scene import SceneParams, random_truth, render_tray

    spec = parse_tray_spec("200")
    params = SceneParams(material="white_foam", tray_px=2380.0, image_size=(2548, 1277), rotation_deg=1.5, tilt_x_deg=2.0,
                         tilt_y_deg=-1.5, background="belt_grey")
    standard = render_tray(spec, random_truth(spec, np.random.default_rng(201)), params, seed=201)
    plan, truth, pale_params, render_seed = draw_scene(SceneRecipe(presets=(200,), show=("leaf_colour=pale_yellow_green",),
                                                                   cell_px=(110.0, 120.0)), 0, 9101)
    pale = render_tray(plan["spec"], truth, pale_params, seed=render_seed)
    return {"standard": (spec, standard), "pale": (plan["spec"], pale)}


def end_to_end(repeats: int) -> dict:
    """Image in, classes and review out, with the shipped classifier (see the module's docstring)."""
    import cv2

    from classifier.memory import keep_freed_image_memory
    from classifier.pipeline import analyse_tray

    keep_freed_image_memory()
    shipped = CellClassifier.load(SHIPPED)
    figures: dict = {}
    cv_threads, torch_threads = cv2.getNumThreads(), torch.get_num_threads()
    try:
        for name, (spec, scene) in _end_to_end_trays().items():
            roi = np.asarray(scene.tray_corners_px)
            analysis = analyse_tray(scene.image, spec, roi=roi, method="cnn", cnn=shipped)  # warm-up
            figures[f"end_to_end_{name}_second_opinions"] = shipped.unsure_count([c.image for c in analysis.cells])
            truth = [t.cls for t in scene.truth]
            figures[f"end_to_end_{name}_cells_right_pct"] = round(
                100 * sum(c.cls == t for c, t in zip(analysis.cells, truth, strict=True)) / len(truth), 1)
            for n in (1, 2):
                cv2.setNumThreads(n)
                torch.set_num_threads(n)
                wall, cpu, classes = [], [], []
                for _ in range(repeats):
                    started, started_cpu = time.perf_counter(), time.process_time()
                    analysis = analyse_tray(scene.image, spec, roi=roi, method="cnn", cnn=shipped)
                    wall.append(time.perf_counter() - started)
                    cpu.append(time.process_time() - started_cpu)
                    classes.append(analysis.timing_ms["classes"])
                figures[f"end_to_end_{name}_200_ms_{n}thread"] = round(1000 * float(np.median(wall)), 1)
                figures[f"end_to_end_{name}_200_cpu_ms_{n}thread"] = round(1000 * float(np.median(cpu)), 1)
                figures[f"end_to_end_{name}_200_cnn_ms_{n}thread"] = round(float(np.median(classes)), 1)
    finally:
        cv2.setNumThreads(cv_threads)
        torch.set_num_threads(torch_threads)
    figures["end_to_end_target_ms"] = 500
    return figures
