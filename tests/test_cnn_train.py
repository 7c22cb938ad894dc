"""Training, checkpoints, inference and evaluation on tiny synthetic cells (seconds, not minutes)."""

import json

import cv2
import numpy as np
import pytest
import torch
from cnn_synth import arrays, cell, write_folder

from classifier.cnn.arch import variant
from classifier.cnn.augment import AugmentConfig, augment, hue_turn
from classifier.cnn.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from classifier.cnn.evaluate import confusion_matrix, confusion_png, evaluate, metrics_from_confusion
from classifier.cnn.inference import CellClassifier, ModelNotFoundError
from classifier.cnn.train import TrainConfig, train

CLASSES = ("empty", "weak", "healthy")
TINY = dict(resolution=32, bn_momentum=0.1, cbam=("head",))


# the colour jitter of the first recipe: the synthetic cells' one cue besides size is their green
MILD = AugmentConfig(brightness=0.25, contrast=0.2, saturation=0.3, channel_gain=0.08, hue_deg=0.0, gamma=(1.0, 1.0),
                     desaturate_probability=0.0)


def _train(seed=0, epochs=2, n=12, n_val=4, lr=3e-3, augment=MILD):
    return train(
        variant("s2", **TINY),
        arrays(n, seed=1),
        arrays(n_val, seed=2),
        TrainConfig(epochs=epochs, batch_size=16, seed=seed, patience=50, lr=lr, augment=augment),
        class_names=CLASSES,
        dataset_sha256="abc",
    )


@pytest.mark.slow
def test_training_is_reproducible_from_its_seed():
    a, b, c = _train(seed=3), _train(seed=3), _train(seed=4)
    state_a, state_b, state_c = a.checkpoint.state_dict, b.checkpoint.state_dict, c.checkpoint.state_dict
    assert all(torch.equal(state_a[k], state_b[k]) for k in state_a)
    assert not all(torch.equal(state_a[k], state_c[k]) for k in state_a)
    assert a.history == [{**h, "elapsed_s": a.history[i]["elapsed_s"]} for i, h in enumerate(b.history)]


@pytest.mark.slow
def test_training_learns_the_classes_and_keeps_the_best_epoch():
    result = _train(epochs=12, n=40, n_val=10, lr=1e-2)
    best = result.history[result.best_epoch - 1]
    assert best["val_acc"] == max(h["val_acc"] for h in result.history)
    assert best["val_acc"] >= 0.9
    assert result.history[-1]["train_loss"] < result.history[0]["train_loss"]


def test_early_stopping_stops_after_patience_epochs():
    result = train(
        variant("s2", **TINY), arrays(3, seed=1), arrays(2, seed=2),
        TrainConfig(epochs=20, batch_size=9, patience=2, lr=1e-9), class_names=CLASSES,
    )
    assert len(result.history) < 20 and result.stopped.startswith("early stop")
    assert len(result.history) - result.best_epoch == 2


def test_checkpoint_carries_what_inference_needs(tmp_path):
    result = _train()
    path = save_checkpoint(tmp_path / "m.pt", result.checkpoint)
    loaded = load_checkpoint(path)
    assert loaded.class_names == CLASSES and loaded.input_size == 32
    assert loaded.dataset_sha256 == "abc" and loaded.model_config == result.checkpoint.model_config
    assert len(loaded.mean_bgr) == 3 and len(loaded.std_bgr) == 3
    assert loaded.training["best_epoch"] == result.best_epoch
    in_memory = CellClassifier.from_checkpoint(result.checkpoint)
    from_file = CellClassifier.load(path)
    rng = np.random.default_rng(5)
    cells = [cell(rng, c, size) for c, size in zip(CLASSES * 2, (60, 33, 416, 90, 125, 31), strict=True)]
    assert from_file.predict(cells) == in_memory.predict(cells)


def test_predict_is_one_forward_pass_per_tray():
    classifier = CellClassifier.from_checkpoint(_train(epochs=1).checkpoint)
    calls = []
    classifier.model.register_forward_hook(lambda module, inputs, output: calls.append(inputs[0].shape))
    rng = np.random.default_rng(0)
    cells = [cell(rng, CLASSES[i % 3], 60 + 7 * i) for i in range(50)]
    results = classifier.predict(cells)
    assert calls == [torch.Size([50, 3, 32, 32])]
    assert len(results) == 50
    for cls, probabilities in results:
        assert set(probabilities) == set(CLASSES) and cls == max(probabilities, key=probabilities.get)
        assert sum(probabilities.values()) == pytest.approx(1.0, abs=1e-5)
    assert classifier.predict([]) == []


def test_missing_or_foreign_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(ModelNotFoundError, match="cullreplant train"):
        CellClassifier.load(tmp_path / "none.pt")
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(2)}, foreign)
    with pytest.raises(CheckpointError, match="not a cullreplant CNN checkpoint"):
        CellClassifier.load(foreign)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        CellClassifier.load(garbage)


def test_quarter_turns_and_flips_only_permute_pixels():
    gen = torch.Generator().manual_seed(0)
    geometric_only = AugmentConfig(scale_min=1.0, scale_max=1.0, shift_fraction=0.0, brightness=0.0, contrast=0.0,
                                   saturation=0.0, channel_gain=0.0, blur_probability=0.0, noise_std=0.0,
                                   hue_deg=0.0, gamma=(1.0, 1.0), desaturate_probability=0.0)
    x = torch.rand(16, 3, 12, 12)
    out = augment(x.clone(), geometric_only, gen)
    for original, turned in zip(x, out, strict=True):
        candidates = [torch.rot90(o, k, (1, 2)) for k in range(4) for o in (original, original.flip(2))]
        assert min(float((c - turned).abs().max()) for c in candidates) < 1e-5


def test_hue_turn_keeps_grey_and_luma_and_a_full_turn_is_identity():
    x = torch.rand(4, 3, 8, 8)
    x[0] = 0.4  # a grey image has no hue to turn
    turned = hue_turn(x, torch.tensor([40.0, 40.0, 360.0, -25.0]))
    luma = torch.tensor([0.114, 0.587, 0.299]).view(1, 3, 1, 1)
    assert torch.allclose((turned * luma).sum(1), (x * luma).sum(1), atol=1e-5)
    assert torch.allclose(turned[0], x[0], atol=1e-5) and torch.allclose(turned[2], x[2], atol=1e-4)
    assert float((turned[1] - x[1]).abs().max()) > 0.01  # a coloured image does change


def test_augmentation_is_seeded_and_stays_in_range():
    x = torch.rand(8, 3, 24, 24)
    a = augment(x.clone(), AugmentConfig(), torch.Generator().manual_seed(7))
    b = augment(x.clone(), AugmentConfig(), torch.Generator().manual_seed(7))
    c = augment(x.clone(), AugmentConfig(), torch.Generator().manual_seed(8))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert a.shape == x.shape and a.min() >= 0 and a.max() <= 1


def test_metrics_from_a_worked_confusion_matrix(tmp_path):
    truth = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2])
    predicted = np.array([0, 0, 1, 1, 2, 2, 2, 2, 0])
    matrix = confusion_matrix(truth, predicted, 3)
    assert matrix.tolist() == [[2, 1, 0], [0, 1, 1], [1, 0, 3]]
    m = metrics_from_confusion(matrix, CLASSES)
    assert m["accuracy"] == pytest.approx(6 / 9, abs=1e-5)
    # empty called weak keeps the machine's action (both culled); weak called healthy and healthy called empty do not
    assert m["cull_decision_accuracy"] == pytest.approx(7 / 9, abs=1e-5)
    assert m["per_class"]["empty"]["precision"] == pytest.approx(2 / 3, abs=1e-5)
    assert m["per_class"]["weak"]["recall"] == pytest.approx(1 / 2, abs=1e-5)
    assert m["per_class"]["healthy"]["f1"] == pytest.approx(2 * 0.75 * 0.75 / 1.5, abs=1e-5)
    png = confusion_png(matrix, CLASSES, tmp_path / "cm.png", title="t")
    image = cv2.imread(str(png))
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 400


def test_evaluate_reports_accuracy_confusion_and_latency():
    classifier = CellClassifier.from_checkpoint(_train(epochs=1).checkpoint)
    images, labels = arrays(5, seed=9)
    result = evaluate(classifier, images, labels, batch_size=7)
    assert result["images"] == 15 and np.array(result["confusion_matrix"]["counts"]).sum() == 15
    assert result["accuracy"] == pytest.approx(np.mean(np.array(result["predicted"]) == labels), abs=1e-5)
    assert result["latency"]["ms_per_image"] > 0
    json.dumps(result)


@pytest.mark.slow
def test_train_and_eval_commands_end_to_end(cli, tmp_path):
    data = write_folder(tmp_path / "cells", trays=5, cells_per_tray=9)
    model = tmp_path / "m.pt"
    trained = cli("train", str(data), "--out", str(model), "--variant", "s2", "--resolution", "32", "--epochs", "2",
                  "--batch-size", "16", "--val-fraction", "0.4", "--no-progress")
    assert trained.returncode == 0, trained.stderr
    metrics = json.loads(model.with_suffix(".metrics.json").read_text())
    assert metrics["train_images"] + metrics["val_images"] == 45 and len(metrics["dataset_sha256"]) == 64
    assert metrics["model_config"]["cbam"] == ["head"] and len(metrics["history"]) == 2
    evaluated = cli("eval", str(model), str(data), "--out", str(tmp_path / "ev"), "--json")
    assert evaluated.returncode == 0, evaluated.stderr
    result = json.loads(evaluated.stdout)
    assert result["images"] == 45 and result["trained_on_sha256"] == metrics["dataset_sha256"]
    assert (tmp_path / "ev" / "confusion.png").is_file() and (tmp_path / "ev" / "metrics.json").is_file()
    # an ensemble manifest (as the shipped classifier is) on the same cells: two copies of the model, asked on every
    # cell, average to the model's own answers
    manifest = tmp_path / "twice.json"
    manifest.write_text(json.dumps({"members": [{"path": "m.pt", "weight": 1}, {"path": "m.pt", "weight": 2}],
                                    "second_opinion_below": 1.0}))
    twice = cli("eval", str(manifest), str(data), "--json")
    assert twice.returncode == 0, twice.stderr
    assert json.loads(twice.stdout)["confusion_matrix"] == result["confusion_matrix"]


@pytest.mark.slow
def test_commands_refuse_bad_input_in_one_line(cli, tmp_path):
    missing = cli("train", str(tmp_path / "nope"), "--out", str(tmp_path / "m.pt"))
    assert missing.returncode == 2 and "not a folder" in missing.stderr and "Traceback" not in missing.stderr
    (tmp_path / "empty").mkdir()
    no_classes = cli("train", str(tmp_path / "empty"), "--out", str(tmp_path / "m.pt"), "--cbam", "neck")
    assert no_classes.returncode == 2 and "unknown place 'neck'" in no_classes.stderr
    no_model = cli("eval", str(tmp_path / "m.pt"), str(tmp_path))
    assert no_model.returncode == 2 and "file not found" in no_model.stderr and "cullreplant train" in no_model.stderr
