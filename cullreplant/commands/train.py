"""`cullreplant train DATA --out MODEL.pt`: train an EfficientNet-CBAM cell classifier on an image-folder data set.

With `--init MODEL.pt` it fine-tunes that checkpoint instead (its architecture, a lower learning rate, a
few epochs, no validation split needed: one corrected tray of 200 cells is enough), mixing replayed
cells into every epoch so the model does not forget what it knew (`--replay DIR`, or rendered ones).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from core.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", metavar="DATA", help="data set: ROOT/{train,val}/<class>/*.png, or one ROOT/<class>/*.png split by tray")
    parser.add_argument("--out", required=True, metavar="MODEL.pt", help="checkpoint to write")
    parser.add_argument("--metrics", metavar="FILE", help="metrics JSON (default: MODEL.metrics.json)")
    parser.add_argument("--variant", default="s1", help="b0..b7 or a CPU variant below B0 (s1, s2); default s1")
    parser.add_argument("--resolution", type=int,
                        help="input size in px (default: the variant's; with --init the checkpoint's, or a new size: "
                             "the convolutions carry over, the network pools globally)")
    parser.add_argument("--width", type=float, help="override the variant's width multiplier")
    parser.add_argument("--depth", type=float, help="override the variant's depth multiplier")
    parser.add_argument("--cbam", default="head", help="CBAM places: none or a comma list of replace_se, after_se, stem, head (default head)")
    parser.add_argument("--init", metavar="MODEL.pt",
                        help="fine-tune this checkpoint (its architecture; --variant, --width, --depth, --cbam ignored)")
    parser.add_argument("--replay", metavar="DIR", help="with --init: data set whose cells are mixed in against forgetting "
                        "(default: rendered now, without the looks the checkpoint's training held out)")
    parser.add_argument("--replay-ratio", type=float, default=2.0, help="with --init: replayed cells per tuned cell (default 2)")
    parser.add_argument("--epochs", type=int, help="default 30; with --init 8")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--lr", type=float, help="default 3e-3; with --init 5e-4")
    parser.add_argument("--weight-decay", type=float, default=0.05)
    parser.add_argument("--label-smoothing", type=float, default=0.1)
    parser.add_argument("--patience", type=int, default=6, help="early stop after this many epochs without validation gain")
    parser.add_argument("--max-minutes", type=float, default=0.0, help="stop after this much training time (0 = no limit)")
    parser.add_argument("--val-fraction", type=float, help="share of trays held out when DATA has no val/ split "
                        "(default 0.15; with --init 0: no validation, the last epoch is kept)")
    parser.add_argument("--bn-stats", choices=("keep", "update"), help="with --init: keep the checkpoint's batch-norm "
                        "statistics or update them from the tuned and replayed cells (default keep: MODEL_CARD.md, fine-tuning)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: on shared cores 2 threads stall)")
    parser.add_argument("--augment", default="", metavar="KEY=VALUE,...",
                        help="change the augmentation (classifier/cnn/augment.py AugmentConfig), e.g. hue_deg=12,gamma=0.8:1.25; "
                        "with --init the base is the checkpoint's own augmentation")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


FINE_TUNE_DEFAULTS = {"epochs": 8, "lr": 5e-4, "val_fraction": 0.0, "bn_stats": "keep"}
TRAIN_DEFAULTS = {"epochs": 30, "lr": 3e-3, "val_fraction": 0.15, "bn_stats": "update"}


def _check(args: argparse.Namespace) -> None:
    for key, value in (FINE_TUNE_DEFAULTS if args.init else TRAIN_DEFAULTS).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    if args.replay and not args.init:
        raise UserError("--replay mixes cells into a fine-tune: it needs --init MODEL.pt")
    if args.bn_stats == "keep" and not args.init:
        raise UserError("--bn-stats keep keeps a checkpoint's batch-norm statistics: it needs --init MODEL.pt")
    if args.epochs < 1 or args.batch_size < 2 or args.patience < 1 or args.threads < 0:
        raise UserError("--epochs and --patience must be >= 1, --batch-size >= 2, --threads >= 0")
    if not (0 <= args.val_fraction < 1 if args.init else 0 < args.val_fraction < 1):
        raise UserError(f"--val-fraction {args.val_fraction:g}: must lie between 0 and 1 (0 only with --init)")
    if args.replay_ratio < 0:
        raise UserError(f"--replay-ratio {args.replay_ratio:g}: must be >= 0")
    if args.lr <= 0 or args.weight_decay < 0 or not 0 <= args.label_smoothing < 1:
        raise UserError("--lr must be > 0, --weight-decay >= 0, --label-smoothing in [0, 1)")


def run(args: argparse.Namespace) -> int:
    _check(args)
    from classifier.cnn.arch import parse_cbam, variant
    from classifier.cnn.checkpoint import load_checkpoint, save_checkpoint
    from classifier.cnn.data import dataset_hash, load_images, scan_image_folder, split_by_tray, split_roots
    from classifier.cnn.preprocess import DEFAULT_MEAN_BGR, DEFAULT_STD_BGR
    from classifier.cnn.replay import data_recipe
    from classifier.cnn.train import TrainConfig, train
    from core.config import CLASSES

    init = load_checkpoint(_one_checkpoint(args.init)) if args.init else None
    if init is not None:
        model_config = init.model_config
        if args.resolution is not None:
            model_config = dataclasses.replace(model_config, resolution=args.resolution)
    else:
        overrides = {"num_classes": len(CLASSES), "cbam": parse_cbam(args.cbam)}
        for key in ("resolution", "width", "depth"):
            if getattr(args, key) is not None:
                overrides[key] = getattr(args, key)
        model_config = variant(args.variant, **overrides)
    roots = split_roots(args.data)
    if roots is not None:
        if "train" not in roots or ("val" not in roots and not init):
            raise UserError(f"data set {args.data}: a built data set needs train/ and val/ (found {', '.join(roots)})")
        train_samples = scan_image_folder(roots["train"])
        val_samples = scan_image_folder(roots["val"]) if "val" in roots else []
        hashed = train_samples + val_samples
    else:
        hashed = scan_image_folder(args.data)
        train_samples, val_samples = split_by_tray(hashed, args.val_fraction, args.seed) if args.val_fraction else (hashed, [])
    size = model_config.resolution
    print(f"data: {len(train_samples)} training and {len(val_samples)} validation images, input {size} px", flush=True)
    digest = dataset_hash(hashed, args.data)
    corrected = train_data = load_images(train_samples, size)
    recipe = data_recipe(args.data)
    if init is not None:
        recipe = recipe or init.training.get("data_recipe", {})
        train_data = _with_replay(args, init, corrected, size)
    config = TrainConfig(augment=_augment(args.augment, init),
        epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, weight_decay=args.weight_decay,
        label_smoothing=args.label_smoothing, patience=args.patience, seed=args.seed, threads=args.threads,
        max_minutes=args.max_minutes, warmup_epochs=0.5 if init else 1.0, keep_bn_stats=args.bn_stats == "keep",
    )
    progress = None
    if not args.no_progress:
        from tqdm import tqdm

        def progress(epoch: int, steps: int):
            return tqdm(range(steps), desc=f"epoch {epoch}/{config.epochs}", unit="batch", leave=True, mininterval=1.0)

    result = train(
        model_config,
        train_data,
        load_images(val_samples, size),
        config,
        class_names=init.class_names if init else CLASSES,
        dataset_sha256=digest,
        progress=progress,
        mean_bgr=init.mean_bgr if init else DEFAULT_MEAN_BGR,
        std_bgr=init.std_bgr if init else DEFAULT_STD_BGR,
        init_state=init.state_dict if init else None,
    )
    result.checkpoint.training["data_recipe"] = recipe
    if init is not None:
        result.checkpoint.training["init"] = {"model": str(args.init), "dataset_sha256": init.dataset_sha256,
                                              "replay": args.replay or "rendered", "replay_ratio": args.replay_ratio,
                                              "tuned_images": len(train_samples),
                                              **_fit_on_corrected(init, result.checkpoint, corrected, args.bn_stats)}
    out = save_checkpoint(args.out, result.checkpoint)
    metrics_path = Path(args.metrics) if args.metrics else out.with_suffix(".metrics.json")
    metrics = {"model": str(out), "dataset": str(args.data), "dataset_sha256": digest,
               "model_config": model_config.to_dict(), **result.checkpoint.training, **result.metrics()}
    metrics_path.write_text(json.dumps(metrics, indent=1) + "\n")
    best = result.history[result.best_epoch - 1]
    verdict = f"validation accuracy {best['val_acc']:.4f}" if best["val_acc"] is not None else "no validation split"
    print(f"kept epoch {result.best_epoch}: {verdict} ({result.stopped}); training accuracy {best['train_acc']:.4f}; "
          f"{result.train_s / 60:.1f} min; wrote {out} and {metrics_path}")
    return 0


# A fine-tune that gets fewer of the very cells it was tuned on right than this has not learnt their look: said, not
# refused (the model is written; `cullreplant eval` on other trays of the look decides)
CORRECTED_FIT_WARNING = 0.8


def _fit_on_corrected(init, tuned, corrected, bn_stats: str) -> dict:
    """How many of the cells it was tuned on the base and the tuned model get right. Not a test of the model (they are
    its training cells), but a fine-tune that does not fit them has learnt nothing of their look: with the checkpoint's
    batch-norm statistics kept, a look that moves the whole picture (a light substrate under a model of dark ones)
    stays out of reach, and the operator should hear so rather than switch to a model that calls it as before."""
    from classifier.cnn.evaluate import evaluate
    from classifier.cnn.inference import CellClassifier

    before, after = (evaluate(CellClassifier.from_checkpoint(c), *corrected)["accuracy"] for c in (init, tuned))
    print(f"cells it was tuned on right (a fit, not a test): base {before:.1%}, tuned {after:.1%}", flush=True)
    if after < CORRECTED_FIT_WARNING:
        remedy = ("its batch-norm statistics were kept (the default): try --bn-stats update, which reaches a look "
                  "that moves the whole picture and may forget others more, then compare both with cullreplant eval"
                  if bn_stats == "keep" else "try more --epochs or a higher --lr, and check the corrected classes")
        print(f"warning: the tuned model gets only {after:.1%} of the cells it was tuned on right "
              f"(under {CORRECTED_FIT_WARNING:.0%}): it has not learnt their look; {remedy}", flush=True)
    return {"corrected_right_before": before, "corrected_right_after": after}


def _one_checkpoint(path: str) -> str:
    """--init takes one network; an ensemble manifest (the shipped default) is refused naming its members."""
    if Path(path).suffix != ".json":
        return path
    try:
        members = [str(Path(path).parent / m["path"]) for m in json.loads(Path(path).read_text())["members"]]
    except (OSError, ValueError, KeyError, TypeError):
        members = []
    named = f": fine-tune one of its members ({', '.join(members)}), then list the new one in a manifest or classify with it" \
        if members else ""
    raise UserError(f"--init {path}: an ensemble manifest, not one checkpoint{named}")


def _augment(text: str, init=None):
    """AugmentConfig with KEY=VALUE changes (a pair as LOW:HIGH), each checked against the known fields. A fine-tune
    starts from the augmentation its checkpoint was trained with: today's stronger colour jitter (hue turns, near-grey
    images) on one tray moved a model trained without it off the looks it knew (MODEL_CARD.md, fine-tuning)."""
    import dataclasses

    from classifier.cnn.augment import AugmentConfig

    stored = init.training.get("augment") if init is not None else None
    base = AugmentConfig.from_dict(stored) if stored else AugmentConfig()
    known = {f.name: f for f in dataclasses.fields(base)}
    changes = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key not in known:
            raise UserError(f"--augment {item!r}: expected KEY=VALUE with KEY one of {', '.join(known)}")
        current = getattr(base, key)
        try:
            if isinstance(current, bool):
                changes[key] = value.lower() in ("1", "true", "yes")
            elif isinstance(current, tuple):
                changes[key] = tuple(float(v) for v in value.split(":"))
            else:
                changes[key] = type(current)(value)
        except ValueError:
            raise UserError(f"--augment {item!r}: {value!r} is not a {type(current).__name__}") from None
    return dataclasses.replace(base, **changes)


def _with_replay(args: argparse.Namespace, init, tuned, size: int):
    """The tuned cells plus `replay_ratio` times as many replayed ones (from --replay or rendered now)."""
    import numpy as np

    from classifier.cnn.replay import replay_from_folder, replay_rendered

    count = int(round(args.replay_ratio * len(tuned[0])))
    if count == 0:
        return tuned
    if args.replay:
        replay = replay_from_folder(args.replay, count, size, args.seed)
    else:
        hold_out = tuple(init.training.get("data_recipe", {}).get("hold_out", ()))
        replay = replay_rendered(count, size, args.seed, hold_out)
    print(f"replay: {len(replay[0])} cells from {args.replay or 'trays rendered now'}", flush=True)
    return np.concatenate([tuned[0], replay[0]]), np.concatenate([tuned[1], replay[1]])
