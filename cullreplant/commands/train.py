"""`cullreplant train DATA --out MODEL.pt`: train an EfficientNet-CBAM cell classifier on an image-folder data set."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from core.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", metavar="DATA", help="data set: ROOT/{train,val}/<class>/*.png, or one ROOT/<class>/*.png split by tray")
    parser.add_argument("--out", required=True, metavar="MODEL.pt", help="checkpoint to write")
    parser.add_argument("--metrics", metavar="FILE", help="metrics JSON (default: MODEL.metrics.json)")
    parser.add_argument("--variant", default="s1", help="b0..b7 or a CPU variant below B0 (s1, s2); default s1")
    parser.add_argument("--resolution", type=int, help="input size in px (default: the variant's)")
    parser.add_argument("--width", type=float, help="override the variant's width multiplier")
    parser.add_argument("--depth", type=float, help="override the variant's depth multiplier")
    parser.add_argument("--cbam", default="head", help="CBAM places: none or a comma list of replace_se, after_se, stem, head (default head)")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--lr", type=float, default=3e-3)
    parser.add_argument("--weight-decay", type=float, default=0.05)
    parser.add_argument("--label-smoothing", type=float, default=0.1)
    parser.add_argument("--patience", type=int, default=6, help="early stop after this many epochs without validation gain")
    parser.add_argument("--max-minutes", type=float, default=0.0, help="stop after this much training time (0 = no limit)")
    parser.add_argument("--val-fraction", type=float, default=0.15, help="share of trays held out when DATA has no val/ split")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: on shared cores 2 threads stall)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _check(args: argparse.Namespace) -> None:
    if args.epochs < 1 or args.batch_size < 2 or args.patience < 1 or args.threads < 0:
        raise UserError("--epochs and --patience must be >= 1, --batch-size >= 2, --threads >= 0")
    if not 0 < args.val_fraction < 1:
        raise UserError(f"--val-fraction {args.val_fraction:g}: must lie between 0 and 1")
    if args.lr <= 0 or args.weight_decay < 0 or not 0 <= args.label_smoothing < 1:
        raise UserError("--lr must be > 0, --weight-decay >= 0, --label-smoothing in [0, 1)")


def run(args: argparse.Namespace) -> int:
    _check(args)
    from classifier.cnn.arch import parse_cbam, variant
    from classifier.cnn.checkpoint import save_checkpoint
    from classifier.cnn.data import dataset_hash, load_images, scan_image_folder, split_by_tray, split_roots
    from classifier.cnn.train import TrainConfig, train
    from core.config import CLASSES

    overrides = {"num_classes": len(CLASSES), "cbam": parse_cbam(args.cbam)}
    for key in ("resolution", "width", "depth"):
        if getattr(args, key) is not None:
            overrides[key] = getattr(args, key)
    model_config = variant(args.variant, **overrides)
    roots = split_roots(args.data)
    if roots is not None:
        if "train" not in roots or "val" not in roots:
            raise UserError(f"data set {args.data}: a built data set needs train/ and val/ (found {', '.join(roots)})")
        train_samples, val_samples = scan_image_folder(roots["train"]), scan_image_folder(roots["val"])
        hashed = train_samples + val_samples
    else:
        hashed = scan_image_folder(args.data)
        train_samples, val_samples = split_by_tray(hashed, args.val_fraction, args.seed)
    size = model_config.resolution
    print(f"data: {len(train_samples)} training and {len(val_samples)} validation images, input {size} px", flush=True)
    digest = dataset_hash(hashed, args.data)
    config = TrainConfig(
        epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, weight_decay=args.weight_decay,
        label_smoothing=args.label_smoothing, patience=args.patience, seed=args.seed, threads=args.threads,
        max_minutes=args.max_minutes,
    )
    progress = None
    if not args.no_progress:
        from tqdm import tqdm

        def progress(epoch: int, steps: int):
            return tqdm(range(steps), desc=f"epoch {epoch}/{config.epochs}", unit="batch", leave=True, mininterval=1.0)

    result = train(
        model_config,
        load_images(train_samples, size),
        load_images(val_samples, size),
        config,
        class_names=CLASSES,
        dataset_sha256=digest,
        progress=progress,
    )
    out = save_checkpoint(args.out, result.checkpoint)
    metrics_path = Path(args.metrics) if args.metrics else out.with_suffix(".metrics.json")
    metrics = {"model": str(out), "dataset": str(args.data), "dataset_sha256": digest,
               "model_config": model_config.to_dict(), **result.checkpoint.training, **result.metrics()}
    metrics_path.write_text(json.dumps(metrics, indent=1) + "\n")
    best = result.history[result.best_epoch - 1]
    print(f"best epoch {result.best_epoch}: validation accuracy {best['val_acc']:.4f} ({result.stopped}); "
          f"{result.train_s / 60:.1f} min; wrote {out} and {metrics_path}")
    return 0
