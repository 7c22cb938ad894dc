"""Training: AdamW with a warm-up and cosine schedule, label smoothing, early stopping, seeded end to end.

The whole data set is held in memory at the model's input size (a few hundred MB at most for the
CPU variants) and augmented in batches, so an epoch on 2 cores is spent in the network. The best
validation epoch's weights are kept; the run stops when validation has not improved for
`patience` epochs or when the time budget is spent.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from classifier.cnn.arch import ModelConfig
from classifier.cnn.augment import AugmentConfig, augment
from classifier.cnn.checkpoint import Checkpoint
from classifier.cnn.inference import normalise, normalise_unit
from classifier.cnn.model import build_model, parameter_count
from classifier.cnn.preprocess import DEFAULT_MEAN_BGR, DEFAULT_STD_BGR


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 30
    batch_size: int = 64
    lr: float = 3e-3
    weight_decay: float = 0.05
    label_smoothing: float = 0.1
    warmup_epochs: float = 1.0
    patience: int = 6
    seed: int = 0
    # One thread: on cores shared with other work, two OpenMP threads stall each other (8x slower measured here)
    threads: int = 1
    max_minutes: float = 0.0  # 0 = no time budget
    # fine-tuning: keep the checkpoint's batch-norm statistics (the layers still learn their scale and shift); one
    # tray of another look mixed into the batches otherwise moves every layer's running mean for all looks
    keep_bn_stats: bool = False
    augment: AugmentConfig = field(default_factory=AugmentConfig)


@dataclass
class TrainResult:
    checkpoint: Checkpoint
    history: list[dict]
    best_epoch: int
    stopped: str
    train_s: float

    def metrics(self) -> dict:
        return {
            "best_epoch": self.best_epoch,
            "stopped": self.stopped,
            "train_s": round(self.train_s, 1),
            "history": self.history,
            "best": self.history[self.best_epoch - 1] if self.history else {},
        }


def seed_everything(seed: int, threads: int) -> torch.Generator:
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    if threads > 0:
        torch.set_num_threads(threads)
    return torch.Generator().manual_seed(seed)


def _evaluate_loss(model, images: np.ndarray, labels: np.ndarray, batch_size: int, mean, std) -> tuple[float, float]:
    model.eval()
    total_loss, correct = 0.0, 0
    with torch.inference_mode():
        for start in range(0, len(images), batch_size * 4):
            x = normalise(images[start : start + batch_size * 4], mean, std)
            y = torch.as_tensor(labels[start : start + batch_size * 4])
            logits = model(x)
            total_loss += F.cross_entropy(logits, y, reduction="sum").item()
            correct += int((logits.argmax(1) == y).sum())
    return total_loss / max(1, len(images)), correct / max(1, len(images))


def _optimiser_and_schedule(model: torch.nn.Module, config: TrainConfig, steps_per_epoch: int):
    """AdamW with a linear warm-up and then a cosine decay to zero over the remaining steps."""
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    total_steps = steps_per_epoch * config.epochs
    warmup = max(1, int(config.warmup_epochs * steps_per_epoch))

    def lr_factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        return 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warmup) / max(1, total_steps - warmup))))

    return optimiser, torch.optim.lr_scheduler.LambdaLR(optimiser, lr_factor)


def _train_epoch(model, optimiser, schedule, train_data, config: TrainConfig, gen: torch.Generator, steps, mean_bgr,
                 std_bgr) -> tuple[int, float, int]:
    """One pass over the shuffled training set: (images seen, summed loss, correct predictions)."""
    images, labels = train_data
    model.train()
    if config.keep_bn_stats:
        for module in model.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.eval()
    order = torch.randperm(len(images), generator=gen).numpy()
    seen, loss_sum, correct = 0, 0.0, 0
    for step in steps:
        index = order[step * config.batch_size : (step + 1) * config.batch_size]
        x = augment(torch.from_numpy(images[index]).float().div_(255.0), config.augment, gen)
        x = normalise_unit(x, mean_bgr, std_bgr).contiguous(memory_format=torch.channels_last)
        y = torch.from_numpy(labels[index])
        logits = model(x)
        loss = F.cross_entropy(logits, y, label_smoothing=config.label_smoothing)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        schedule.step()
        seen += len(index)
        loss_sum += loss.item() * len(index)
        correct += int((logits.argmax(1) == y).sum())
        if hasattr(steps, "set_postfix"):
            steps.set_postfix(loss=f"{loss_sum / seen:.3f}", acc=f"{correct / seen:.3f}")
    return seen, loss_sum, correct


def _stop_reason(config: TrainConfig, validate: bool, epoch: int, best_epoch: int, started: float) -> str | None:
    if validate and epoch - best_epoch >= config.patience:
        return f"early stop: no validation gain for {config.patience} epochs"
    if config.max_minutes and time.perf_counter() - started > config.max_minutes * 60:
        return f"time budget of {config.max_minutes:g} min spent"
    return None


def train(
    model_config: ModelConfig,
    train_data: tuple[np.ndarray, np.ndarray],
    val_data: tuple[np.ndarray, np.ndarray],
    config: TrainConfig,
    *,
    class_names: tuple[str, ...],
    dataset_sha256: str = "",
    progress: Callable[[int, int], object] | None = None,
    mean_bgr=DEFAULT_MEAN_BGR,
    std_bgr=DEFAULT_STD_BGR,
    init_state: dict | None = None,
) -> TrainResult:
    """Train on uint8 N x 3 x S x S BGR images (S = model_config.resolution) with integer labels.

    `init_state`: start from these weights (fine-tuning) instead of a random initialisation. With an
    empty validation set (a single corrected tray) every epoch is run and the last one is kept.
    `progress(epoch, steps)` may return a wrapper for the step iterator (e.g. a tqdm bar)."""
    images, labels = train_data
    if len(images) == 0:
        raise ValueError("the training set must not be empty")
    validate = len(val_data[0]) > 0
    gen = seed_everything(config.seed, config.threads)
    model = build_model(model_config)
    if init_state is not None:
        model.load_state_dict(init_state)
    # channels-last halves the depthwise convolutions' backward time on CPU
    model = model.to(memory_format=torch.channels_last)
    steps_per_epoch = math.ceil(len(images) / config.batch_size)
    optimiser, schedule = _optimiser_and_schedule(model, config, steps_per_epoch)
    history: list[dict] = []
    best_state, best_key, best_epoch = None, None, 0
    stopped = "epochs"
    started = time.perf_counter()
    for epoch in range(1, config.epochs + 1):
        steps = range(steps_per_epoch)
        if progress is not None:
            steps = progress(epoch, steps_per_epoch) or steps
        seen, loss_sum, correct = _train_epoch(model, optimiser, schedule, train_data, config, gen, steps, mean_bgr,
                                               std_bgr)
        val_loss, val_acc = _evaluate_loss(model, *val_data, config.batch_size, mean_bgr, std_bgr) if validate else (0.0, 0.0)
        history.append({
            "epoch": epoch,
            "train_loss": round(loss_sum / seen, 5),
            "train_acc": round(correct / seen, 5),
            "val_loss": round(val_loss, 5) if validate else None,
            "val_acc": round(val_acc, 5) if validate else None,
            "lr": schedule.get_last_lr()[0],
            "elapsed_s": round(time.perf_counter() - started, 1),
        })
        key = (val_acc, -val_loss) if validate else (epoch, 0.0)  # no validation: the last epoch
        if best_key is None or key > best_key:
            best_key, best_epoch, best_state = key, epoch, copy.deepcopy(model.state_dict())
        reason = _stop_reason(config, validate, epoch, best_epoch, started)
        if reason is not None:
            stopped = reason
            break
    train_s = time.perf_counter() - started
    model.load_state_dict(best_state)
    training = {
        "train_config": {k: v for k, v in asdict(config).items() if k != "augment"},
        "augment": config.augment.to_dict(),
        "train_images": int(len(images)),
        "val_images": int(len(val_data[0])),
        "parameters": parameter_count(model),
        "best_epoch": best_epoch,
        "best_val_acc": best_key[0] if validate else None,
        "fine_tuned": init_state is not None,
        "stopped": stopped,
        "train_s": round(train_s, 1),
    }
    return TrainResult(_checkpoint(model, model_config, class_names, mean_bgr, std_bgr, dataset_sha256, training), history,
                       best_epoch, stopped, train_s)


def _checkpoint(model, model_config: ModelConfig, class_names, mean_bgr, std_bgr, dataset_sha256: str,
                training: dict) -> Checkpoint:
    return Checkpoint(
        model_config=model_config,
        state_dict={k: v.detach().contiguous().clone() for k, v in model.state_dict().items()},
        class_names=tuple(class_names),
        input_size=model_config.resolution,
        mean_bgr=tuple(mean_bgr),
        std_bgr=tuple(std_bgr),
        dataset_sha256=dataset_sha256,
        training=training,
    )
