"""`cullreplant eval MODEL DATA`: accuracy, per-class P/R/F1, confusion matrix (JSON + PNG) and latency of the network on
cell images; on a folder of labelled photographs (labels.json), what the whole pipeline would decide (classifier/photo_score.py)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", metavar="MODEL.pt", help="checkpoint from `cullreplant train` (or an ensemble manifest .json)")
    parser.add_argument("data", metavar="DATA", help="ROOT/<class>/*.png, a built data set (its test/ split is used), or photographs "
                        "with labels.json files (or one labels.json): scored through the whole pipeline")
    parser.add_argument("--out", metavar="DIR", help="write metrics.json and confusion.png here (default: print only)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: on shared cores 2 threads stall)")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    parser.add_argument("--config", metavar="FILE", help="TOML over the built-in defaults (photographs: the classifier's standard, "
                        "the evidence rule, cull.confidence_min)")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from classifier.cnn.data import dataset_hash, load_images, read_manifest, scan_image_folder, split_roots
    from classifier.cnn.evaluate import confusion_png, evaluate, subset_report
    from classifier.cnn.inference import CellClassifier

    if args.threads > 0:
        torch.set_num_threads(args.threads)
    classifier = CellClassifier.load(args.model)
    labels = labelled_photographs(Path(args.data))
    if labels:
        return _photographs(args, classifier, labels)
    roots = split_roots(args.data)
    root = roots.get("test", roots.get("val")) if roots else Path(args.data)
    samples = scan_image_folder(root, classifier.class_names)
    images, labels = load_images(samples, classifier.input_size)
    result = evaluate(classifier, images, labels)
    predicted = np.array(result.pop("predicted"))
    wrong = [{"image": str(s.path), "true": classifier.class_names[s.label], "predicted": classifier.class_names[p]}
             for s, p in zip(samples, predicted, strict=True) if p != s.label]
    result.update({"model": str(args.model), "data": str(root), "dataset_sha256": dataset_hash(samples, root),
                   "trained_on_sha256": classifier.checkpoint.dataset_sha256,
                   "subsets": subset_report(samples, predicted, read_manifest(root), classifier.class_names),
                   "misclassified": wrong})
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(result, indent=1) + "\n")
        matrix = np.array(result["confusion_matrix"]["counts"])
        confusion_png(matrix, classifier.class_names, out / "confusion.png", title=f"{Path(args.model).name} on {root.name}")
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print(f"{result['images']} images from {root}: accuracy {result['accuracy']:.4f}, "
          f"cull decision (healthy kept, empty and weak culled) {result['cull_decision_accuracy']:.4f}")
    for name, m in result["per_class"].items():
        print(f"  {name:8} precision {m['precision']:.4f}  recall {m['recall']:.4f}  F1 {m['f1']:.4f}  ({m['support']} images)")
    print(f"  confusion (rows true, columns predicted {', '.join(classifier.class_names)}): {result['confusion_matrix']['counts']}")
    for name, entry in result["subsets"].items():
        versus = f", threshold method {entry['threshold_accuracy']:.4f}" if "threshold_accuracy" in entry else ""
        print(f"  {name}: {entry['images']} images, accuracy {entry['cnn_accuracy']:.4f}, "
              f"cull decision {entry['cull_decision_accuracy']:.4f}{versus}")
    print(f"  latency {result['latency']['ms_per_image']} ms per image in batches of {result['latency']['batch_size']}")
    if args.out:
        print(f"  wrote {Path(args.out) / 'metrics.json'} and {Path(args.out) / 'confusion.png'}")
    return 0


def labelled_photographs(data: Path) -> list[Path]:
    """The labels.json files DATA stands for: itself, or those under a folder that is no cell-image data set."""
    from classifier.cnn.data import split_roots
    from core.config import CLASSES

    if data.is_file() and data.suffix == ".json":
        return [data]
    if data.is_dir() and split_roots(data) is None and not any((data / name).is_dir() for name in CLASSES):
        return sorted(data.rglob("labels.json"))
    return []


def _usable_trays(labels: list[Path]) -> tuple[list, list[str]]:
    """The trays of every labels file that can be read, and why each other one cannot. One file given alone that
    cannot be read is an error; in a folder of them, one person's mistake in one file does not stop the others'
    trays being scored: it is named in the report instead."""
    from classifier.cnn.data import DatasetError
    from classifier.cnn.datasets import trays_from_labels

    trays, unusable = [], []
    for path in labels:
        try:
            trays.extend(trays_from_labels(path))
        except DatasetError as exc:
            if len(labels) == 1:
                raise
            unusable.append(str(exc))
    return trays, unusable


def _photographs(args: argparse.Namespace, classifier, labels: list[Path]) -> int:
    from classifier.cnn.data import DatasetError
    from classifier.cnn.datasets import analyse_photo_tray
    from classifier.errors import ImageError, RoiError
    from classifier.photo_score import score_photographs
    from core.config import load_config

    config = load_config(args.config)
    trays, unusable = _usable_trays(labels)
    unlabelled = [t for t in trays if not t.truth]
    if len(unlabelled) == len(trays):
        why = "".join(f"; {reason}" for reason in unusable)
        raise DatasetError(f"{args.data}: no tray in its usable labels.json files names its cells' classes; nothing to score{why}")
    score = score_photographs([t for t in trays if t.truth],
                              lambda tray: analyse_photo_tray(tray, method="cnn", config=config.classifier, cnn=classifier),
                              config.cull.confidence_min, (RoiError, ImageError, DatasetError))
    result = {"kind": "labelled photographs, whole pipeline (region, grid, evidence rule, review)", "model": str(args.model),
              "data": str(args.data), "labels_files": len(labels), "unusable_labels_files": unusable, **score.to_dict()}
    if args.out:
        import numpy as np

        from classifier.cnn.evaluate import confusion_png

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(result, indent=1) + "\n")
        confusion_png(np.array(result["confusion_matrix"]["counts"]), tuple(result["confusion_matrix"]["classes"]),
                      out / "confusion.png", title=f"{Path(args.model).name} on {Path(args.data).name} (whole pipeline)")
    if args.json:
        print(json.dumps(result, indent=1))
        return 0

    def percent(value: float | None) -> str:
        return "n/a" if value is None else f"{100 * value:.1f} %"

    print(f"{score.trays} labelled trays from {len(labels)} labels files in {args.data}, through the whole pipeline "
          f"(region, grid, evidence rule, review) with {args.model}:")
    print(f"  clear cells {score.clear}: 3-class {percent(result['accuracy'])}, cull decision (healthy kept, empty and weak "
          f"culled) {percent(result['cull_decision_accuracy'])}; wrong cull decisions the machine would act on blindly: "
          f"{score.wrong_decisions_acted_on}")
    if score.borderline:
        print(f"  borderline cells {score.borderline}: {score.borderline_right} as labelled (not in the figures above)")
    print(f"  trays held for review: {score.trays_for_review} of {score.trays}")
    for tray in score.per_tray:
        review = tray["review"]
        why = f"; review: {review['reason']}" if review["needed"] else ""
        print(f"    {tray['tray']}: {tray['right']} of {tray['clear_cells']} clear cells right, grid {tray['grid']}{why}")
    for refusal in score.refused:
        print(f"  refused ({score.refused_clear_cells} clear cells not scored): {refusal}")
    for reason in unusable:
        print(f"  not scored: {reason}")
    print(f"  confusion (rows true, columns predicted {', '.join(result['confusion_matrix']['classes'])}): "
          f"{result['confusion_matrix']['counts']}")
    for wrong in score.wrong:
        acted = " (acted on blindly)" if wrong["acted_on"] and wrong["cull_decision_wrong"] else ""
        print(f"  wrong: {wrong['tray']} ({wrong['row']},{wrong['col']}) {wrong['true']} -> {wrong['predicted']} "
              f"p {wrong['confidence']:.2f}{acted}{': ' + wrong['why'] if wrong['why'] else ''}")
    if args.out:
        print(f"  wrote {Path(args.out) / 'metrics.json'} and {Path(args.out) / 'confusion.png'}")
    return 0
