"""`cullreplant eval MODEL DATA`: accuracy, per-class P/R/F1, confusion matrix (JSON + PNG) and latency."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", metavar="MODEL.pt", help="checkpoint from `cullreplant train`")
    parser.add_argument("data", metavar="DATA", help="ROOT/<class>/*.png, or a built data set (its test/ split is used)")
    parser.add_argument("--out", metavar="DIR", help="write metrics.json and confusion.png here (default: print only)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: on shared cores 2 threads stall)")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from classifier.cnn.data import dataset_hash, load_images, read_manifest, scan_image_folder, split_roots
    from classifier.cnn.evaluate import confusion_png, evaluate, subset_report
    from classifier.cnn.inference import CellClassifier

    if args.threads > 0:
        torch.set_num_threads(args.threads)
    classifier = CellClassifier.load(args.model)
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
