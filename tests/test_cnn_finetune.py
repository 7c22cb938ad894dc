"""`cullreplant train --init`: fine-tuning a checkpoint on one corrected tray, with replay against forgetting."""

import json

import numpy as np
import pytest
import torch
from cnn_synth import write_folder
from conftest import run_cli

from classifier.cnn.checkpoint import load_checkpoint
from classifier.cnn.replay import replay_rendered


@pytest.fixture(scope="module")
def base_model(tmp_path_factory):
    """One small trained checkpoint and its data for the module's tests (they read them, never write them)."""
    root = tmp_path_factory.mktemp("base")
    data = write_folder(root / "base", trays=5, cells_per_tray=9)
    model = root / "base.pt"
    trained = run_cli("train", str(data), "--out", str(model), "--variant", "s2", "--resolution", "32", "--epochs", "2",
                      "--batch-size", "16", "--val-fraction", "0.4", "--no-progress")
    assert trained.returncode == 0, trained.stderr
    return model, data


@pytest.mark.slow
def test_fine_tune_from_one_tray_without_validation_mixes_in_replay(cli, tmp_path, base_model):
    model, replay = base_model
    tray = write_folder(tmp_path / "tray", trays=1, cells_per_tray=12, seed=5)  # one tray: nothing to split
    tuned = tmp_path / "tuned.pt"
    run = cli("train", str(tray), "--init", str(model), "--out", str(tuned), "--replay", str(replay),
              "--replay-ratio", "1.5", "--epochs", "3", "--batch-size", "8", "--no-progress")
    assert run.returncode == 0, run.stderr
    assert "replay: 18 cells" in run.stdout and "no validation split" in run.stdout
    metrics = json.loads(tuned.with_suffix(".metrics.json").read_text())
    assert metrics["fine_tuned"] and metrics["train_images"] == 12 + 18 and metrics["val_images"] == 0
    assert metrics["best_epoch"] == 3 and metrics["history"][0]["val_acc"] is None  # the last epoch is kept
    assert metrics["init"]["model"] == str(model) and metrics["init"]["tuned_images"] == 12
    before, after = load_checkpoint(model), load_checkpoint(tuned)
    assert before.model_config == after.model_config and before.mean_bgr == after.mean_bgr
    changed = [k for k in before.state_dict if not torch.equal(before.state_dict[k], after.state_dict[k])]
    assert changed  # the weights moved from the checkpoint's, not from a fresh start ...
    fresh = cli("eval", str(tuned), str(tray), "--json")
    assert fresh.returncode == 0 and json.loads(fresh.stdout)["images"] == 12


@pytest.mark.slow
def test_fine_tune_at_a_new_input_size_starts_from_the_checkpoints_weights(cli, tmp_path, base_model):
    model, data = base_model
    tuned = tmp_path / "tuned48.pt"
    run = cli("train", str(data), "--init", str(model), "--resolution", "48", "--bn-stats", "update", "--out", str(tuned),
              "--epochs", "1", "--batch-size", "16", "--no-progress")
    assert run.returncode == 0, run.stderr
    assert "input 48 px" in run.stdout
    before, after = load_checkpoint(model), load_checkpoint(tuned)
    assert before.model_config.resolution == 32 and after.model_config.resolution == 48
    assert after.model_config.stages == before.model_config.stages and after.model_config.width == before.model_config.width
    assert before.state_dict.keys() == after.state_dict.keys()  # the same network, its weights carried over
    evaluated = cli("eval", str(tuned), str(data), "--json")
    assert evaluated.returncode == 0, evaluated.stderr
    assert json.loads(evaluated.stdout)["images"] == 45


@pytest.mark.slow
def test_fine_tune_refusals_are_one_line(cli, tmp_path, base_model):
    model, data = base_model
    no_init = cli("train", str(data), "--out", str(tmp_path / "x.pt"), "--replay", str(data))
    assert no_init.returncode == 2 and "needs --init" in no_init.stderr and "Traceback" not in no_init.stderr
    keep = cli("train", str(data), "--out", str(tmp_path / "x.pt"), "--bn-stats", "keep")
    assert keep.returncode == 2 and "needs --init" in keep.stderr
    bad_ratio = cli("train", str(data), "--init", str(model), "--out", str(tmp_path / "x.pt"), "--replay-ratio", "-1")
    assert bad_ratio.returncode == 2 and "--replay-ratio" in bad_ratio.stderr
    bad_augment = cli("train", str(data), "--out", str(tmp_path / "x.pt"), "--augment", "hue=10")
    assert bad_augment.returncode == 2 and "KEY one of flips" in bad_augment.stderr
    bad_value = cli("train", str(data), "--out", str(tmp_path / "x.pt"), "--augment", "hue_deg=lots")
    assert bad_value.returncode == 2 and "'lots' is not a float" in bad_value.stderr
    missing = cli("train", str(data), "--init", str(tmp_path / "none.pt"), "--out", str(tmp_path / "x.pt"))
    assert missing.returncode == 2 and "file not found" in missing.stderr
    manifest = tmp_path / "pair.json"
    manifest.write_text(json.dumps({"members": [{"path": model.name, "weight": 1.0}]}))
    ensemble = cli("train", str(data), "--init", str(manifest), "--out", str(tmp_path / "x.pt"))
    member = manifest.parent / model.name  # a member's path is read beside its manifest
    assert ensemble.returncode == 2 and "an ensemble manifest" in ensemble.stderr and str(member) in ensemble.stderr


@pytest.mark.slow
def test_rendered_replay_keeps_held_out_looks_out_and_is_seeded():
    held = ("tray_material=white_foam", "tray_material=stained_foam", "tray_material=black_plastic")
    images, labels = replay_rendered(12, 24, seed=3, hold_out=held, max_trays=1)
    again, again_labels = replay_rendered(12, 24, seed=3, hold_out=held, max_trays=1)
    assert images.shape == (12, 3, 24, 24) and set(labels.tolist()) <= {0, 1, 2}
    assert np.array_equal(images, again) and np.array_equal(labels, again_labels)
    # only grey plastic was left to draw: the rims around the cells are mid-grey, not white or black
    rim = images[:, :, :2, :].reshape(12, 3, -1).mean(2).mean(1)
    assert np.median(rim) < 170


@pytest.fixture
def standard_look_model(tmp_path):
    """A tiny model that knows the synthetic standard look (dark substrate, green leaves), as a checkpoint."""
    from cnn_synth import arrays

    from classifier.cnn.arch import variant
    from classifier.cnn.augment import AugmentConfig
    from classifier.cnn.checkpoint import save_checkpoint
    from classifier.cnn.train import TrainConfig, train

    mild = AugmentConfig(brightness=0.25, contrast=0.2, saturation=0.3, channel_gain=0.08, hue_deg=0.0, gamma=(1.0, 1.0),
                         desaturate_probability=0.0)
    result = train(variant("s2", resolution=32, bn_momentum=0.1, cbam=("head",)), arrays(40, seed=1), arrays(10, seed=2),
                   TrainConfig(epochs=12, batch_size=16, patience=50, lr=1e-2, augment=mild),
                   class_names=("empty", "weak", "healthy"))
    assert result.history[result.best_epoch - 1]["val_acc"] >= 0.9
    return save_checkpoint(tmp_path / "standard.pt", result.checkpoint)


@pytest.mark.slow
def test_fine_tune_on_one_tray_of_an_unseen_look_learns_that_look_and_keeps_the_others(cli, tmp_path, standard_look_model):
    """The recipe (the command's defaults: the checkpoint's own augmentation and batch-norm statistics, replay) on a
    look the base model never saw: that look's other trays get better, the standard look's trays stay. (Updating the
    batch-norm statistics from the mixed batches instead took the standard look from 0.94 to 0.78 here.)"""
    model = standard_look_model
    replay = write_folder(tmp_path / "replay", trays=4, cells_per_tray=30, seed=10, size=32)
    tray = write_folder(tmp_path / "pale-tray", trays=1, cells_per_tray=30, seed=11, size=32, look="pale")
    pale = write_folder(tmp_path / "pale-others", trays=3, cells_per_tray=30, seed=12, size=32, look="pale")
    standard = write_folder(tmp_path / "standard-others", trays=3, cells_per_tray=30, seed=13, size=32)
    tuned = tmp_path / "tuned.pt"
    run = cli("train", str(tray), "--init", str(model), "--out", str(tuned), "--replay", str(replay), "--batch-size", "8",
              "--no-progress")
    assert run.returncode == 0, run.stderr
    metrics = json.loads(tuned.with_suffix(".metrics.json").read_text())
    assert metrics["augment"]["hue_deg"] == 0.0 and metrics["train_config"]["keep_bn_stats"]  # the checkpoint's own

    def accuracy(checkpoint, data) -> float:
        done = cli("eval", str(checkpoint), str(data), "--json")
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout)["accuracy"]

    before, after = accuracy(model, pale), accuracy(tuned, pale)
    kept_before, kept_after = accuracy(model, standard), accuracy(tuned, standard)
    print(f"pale look {before:.3f} -> {after:.3f}; standard look {kept_before:.3f} -> {kept_after:.3f}")
    assert after >= before + 0.25
    assert kept_after >= kept_before - 0.05
