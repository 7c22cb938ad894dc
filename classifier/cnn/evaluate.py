"""Evaluation: accuracy, per-class precision / recall / F1, the confusion matrix (JSON and PNG), latency."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

KEPT_CLASS = "healthy"


def confusion_matrix(truth: np.ndarray, predicted: np.ndarray, n_classes: int) -> np.ndarray:
    """Rows are the true class, columns the predicted class (as in the paper's Fig. 4)."""
    matrix = np.zeros((n_classes, n_classes), np.int64)
    np.add.at(matrix, (np.asarray(truth, np.int64), np.asarray(predicted, np.int64)), 1)
    return matrix


def metrics_from_confusion(matrix: np.ndarray, class_names: tuple[str, ...]) -> dict:
    total = int(matrix.sum())
    per_class = {}
    for i, name in enumerate(class_names):
        tp = int(matrix[i, i])
        predicted = int(matrix[:, i].sum())
        actual = int(matrix[i, :].sum())
        precision = tp / predicted if predicted else 0.0
        recall = tp / actual if actual else 0.0
        f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
        per_class[name] = {"precision": round(precision, 5), "recall": round(recall, 5), "f1": round(f1, 5), "support": actual}
    kept = [i for i, name in enumerate(class_names) if name == KEPT_CLASS]
    # the machine's action: healthy cells kept, the others culled and replanted (cull.classes), so confusing
    # empty with weak costs nothing, and healthy with either a seedling or a failed cell left
    same_action = matrix[np.ix_(kept, kept)].sum() + np.delete(np.delete(matrix, kept, 0), kept, 1).sum()
    return {
        "images": total,
        "accuracy": round(float(np.trace(matrix)) / total, 5) if total else 0.0,
        "cull_decision_accuracy": round(float(same_action) / total, 5) if total else 0.0,
        "per_class": per_class,
        "confusion_matrix": {"rows_true_cols_predicted": list(class_names), "counts": matrix.tolist()},
    }


def confusion_png(matrix: np.ndarray, class_names: tuple[str, ...], path: str | Path, title: str = "") -> Path:
    """A confusion-matrix figure: counts and row percentages, darker for more, true class down the side."""
    n = len(class_names)
    cell, left, top = 150, 130, 90 if title else 60
    width, height = left + n * cell + 20, top + n * cell + 70
    image = np.full((height, width, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    rows = matrix.sum(1, keepdims=True).clip(min=1)
    shares = matrix / rows
    for i in range(n):
        for j in range(n):
            x0, y0 = left + j * cell, top + i * cell
            shade = int(255 - 200 * shares[i, j])
            image[y0 : y0 + cell, x0 : x0 + cell] = (255, shade, shade)  # BGR: blue for high shares
            colour = (255, 255, 255) if shares[i, j] > 0.55 else (0, 0, 0)
            _centred(image, f"{matrix[i, j]}", (x0 + cell // 2, y0 + cell // 2 - 8), font, 0.9, colour, 2)
            _centred(image, f"{100 * shares[i, j]:.1f}%", (x0 + cell // 2, y0 + cell // 2 + 26), font, 0.6, colour, 1)
            cv2.rectangle(image, (x0, y0), (x0 + cell, y0 + cell), (120, 120, 120), 1)
        _centred(image, class_names[i], (left // 2, top + i * cell + cell // 2), font, 0.6, (0, 0, 0), 1)
        _centred(image, class_names[i], (left + i * cell + cell // 2, top - 15), font, 0.6, (0, 0, 0), 1)
    _centred(image, "predicted class", (left + n * cell // 2, top + n * cell + 40), font, 0.6, (0, 0, 0), 1)
    cv2.putText(image, "true", (10, top - 15), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    if title:
        _centred(image, title, (width // 2, 30), font, 0.7, (0, 0, 0), 2)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")
    return path


def _centred(image, text, centre, font, scale, colour, thickness) -> None:
    (w, h), _ = cv2.getTextSize(text, font, scale, thickness)
    cv2.putText(image, text, (int(centre[0] - w / 2), int(centre[1] + h / 2)), font, scale, colour, thickness, cv2.LINE_AA)


def evaluate(classifier, images_u8: np.ndarray, labels: np.ndarray, batch_size: int = 200) -> dict:
    """Metrics of a `CellClassifier` (or a `CellEnsemble`) on prepared N x 3 x S x S uint8 images, plus its latency per
    batch and image."""
    predicted = []
    started = time.perf_counter()
    for start in range(0, len(images_u8), batch_size):
        predicted.append(classifier.probabilities(images_u8[start : start + batch_size]).argmax(1))
    elapsed = time.perf_counter() - started
    predicted = np.concatenate(predicted) if predicted else np.zeros(0, np.int64)
    matrix = confusion_matrix(labels, predicted, len(classifier.class_names))
    result = metrics_from_confusion(matrix, classifier.class_names)
    result["latency"] = {
        "batch_size": batch_size,
        "ms_per_image": round(1000 * elapsed / max(1, len(images_u8)), 3),
        "note": "network only, inputs already resized; see bench/bench_cnn.py for whole-tray figures",
    }
    result["predicted"] = predicted.tolist()
    return result


def subset_report(samples, predicted: np.ndarray, manifest: dict, class_names: tuple[str, ...]) -> dict:
    """Accuracy on the cells a manifest flags (neighbour leaves crossing in; per tray material; per look), beside the
    threshold method's accuracy on the same cells where the manifest holds its verdict."""
    rows = [manifest.get(s.path.resolve()) for s in samples]
    if not any(rows):
        return {}
    subsets: dict[str, list[int]] = {"crossing_in": [], "no_crossing": []}
    for i, row in enumerate(rows):
        if row is None:
            continue
        subsets["crossing_in" if row.get("crossing_in") == "1" else "no_crossing"].append(i)
        if row.get("material"):
            subsets.setdefault(f"material={row['material']}", []).append(i)
        for look in filter(None, (row.get("looks") or "").split(";")):  # scene.looks: one subset per axis value
            subsets.setdefault(f"look:{look}", []).append(i)
    report = {}
    for name, indices in subsets.items():
        if not indices:
            continue
        truth = np.array([samples[i].label for i in indices])
        kept = class_names.index(KEPT_CLASS) if KEPT_CLASS in class_names else -1
        entry = {"images": len(indices), "cnn_accuracy": round(float(np.mean(predicted[indices] == truth)), 5),
                 "cull_decision_accuracy": round(float(np.mean((predicted[indices] == kept) == (truth == kept))), 5)}
        verdicts = [rows[i].get("threshold_class") for i in indices]
        if all(verdicts):
            entry["threshold_accuracy"] = round(float(np.mean([class_names.index(v) == t for v, t in zip(verdicts, truth, strict=True)])), 5)
        report[name] = entry
    return report


def tray_latency_ms(classifier, cells_bgr: list[np.ndarray], repeats: int = 5) -> tuple[float, float]:
    """Median wall time and median process CPU time (ms) of one `predict` over a tray's cells (resize + forward +
    softmax). On cores shared with other work the CPU time is what the same call takes on an idle machine."""
    classifier.predict(cells_bgr)
    wall, cpu = [], []
    for _ in range(repeats):
        started, started_cpu = time.perf_counter(), time.process_time()
        classifier.predict(cells_bgr)
        wall.append(time.perf_counter() - started)
        cpu.append(time.process_time() - started_cpu)
    return round(1000 * float(np.median(wall)), 2), round(1000 * float(np.median(cpu)), 2)
