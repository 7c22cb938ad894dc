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


@pytest.fixture(scope="module")
def unseen_look(tmp_path_factory):
    """A tiny model that knows the synthetic standard look (dark substrate, green leaves), as a checkpoint, and the
    folders of a fine-tune on a look it never saw: light substrate, pale leaves (cnn_synth "pale"), which moves the
    whole picture, not the leaves alone. The tests read them, never write them."""
    from cnn_synth import arrays

    from classifier.cnn.arch import variant
    from classifier.cnn.augment import AugmentConfig
    from classifier.cnn.checkpoint import save_checkpoint
    from classifier.cnn.train import TrainConfig, train

    root = tmp_path_factory.mktemp("unseen-look")
    mild = AugmentConfig(brightness=0.25, contrast=0.2, saturation=0.3, channel_gain=0.08, hue_deg=0.0, gamma=(1.0, 1.0),
                         desaturate_probability=0.0)
    result = train(variant("s2", resolution=32, bn_momentum=0.1, cbam=("head",)), arrays(40, seed=1), arrays(10, seed=2),
                   TrainConfig(epochs=12, batch_size=16, patience=50, lr=1e-2, augment=mild),
                   class_names=("empty", "weak", "healthy"))
    assert result.history[result.best_epoch - 1]["val_acc"] >= 0.9
    return {
        "model": save_checkpoint(root / "standard.pt", result.checkpoint),
        "replay": write_folder(root / "replay", trays=4, cells_per_tray=30, seed=10, size=32),
        "tray": write_folder(root / "pale-tray", trays=1, cells_per_tray=30, seed=11, size=32, look="pale"),
        "pale": write_folder(root / "pale-others", trays=3, cells_per_tray=30, seed=12, size=32, look="pale"),
        "standard": write_folder(root / "standard-others", trays=3, cells_per_tray=30, seed=13, size=32),
    }


def _tune(cli, look: dict, out, *extra: str) -> tuple[str, dict]:
    """`train` on the unseen look's one tray from the standard-look model, with replay: (stdout, metrics)."""
    run = cli("train", str(look["tray"]), "--init", str(look["model"]), "--out", str(out), "--replay", str(look["replay"]),
              "--batch-size", "8", "--no-progress", *extra)
    assert run.returncode == 0, run.stderr
    return run.stdout, json.loads(out.with_suffix(".metrics.json").read_text())


def _accuracy(cli, checkpoint, data) -> float:
    done = cli("eval", str(checkpoint), str(data), "--json")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)["accuracy"]


FIT_WARNING = "warning: the tuned model gets only"


@pytest.mark.slow
def test_fine_tune_keeps_the_look_it_knew_and_reports_its_fit_on_the_corrected_tray(cli, tmp_path, unseen_look):
    """The command's defaults (the checkpoint's own augmentation and batch-norm statistics, replay): the standard
    look's trays stay. The kept statistics may not reach a look that moves the whole picture (this one was learnt on
    one machine and not on another, for every seed tried: MODEL_CARD.md, fine-tuning), so the command reports how many
    of the tuned cells the base and the tuned model get right, the same figures `eval` gives, and warns when the tuned
    one fits them poorly."""
    tuned = tmp_path / "tuned.pt"
    stdout, metrics = _tune(cli, unseen_look, tuned)
    assert metrics["augment"]["hue_deg"] == 0.0 and metrics["train_config"]["keep_bn_stats"]  # the checkpoint's own
    fit = metrics["init"]
    assert fit["corrected_right_before"] == _accuracy(cli, unseen_look["model"], unseen_look["tray"])
    assert fit["corrected_right_after"] == _accuracy(cli, tuned, unseen_look["tray"])
    assert f"base {fit['corrected_right_before']:.1%}, tuned {fit['corrected_right_after']:.1%}" in stdout
    assert (FIT_WARNING in stdout) == (fit["corrected_right_after"] < 0.8)
    kept_before = _accuracy(cli, unseen_look["model"], unseen_look["standard"])
    kept_after = _accuracy(cli, tuned, unseen_look["standard"])
    print(f"tuned cells {fit['corrected_right_before']:.3f} -> {fit['corrected_right_after']:.3f}; "
          f"standard look {kept_before:.3f} -> {kept_after:.3f}")
    assert kept_after >= kept_before - 0.05


@pytest.mark.slow
def test_a_fine_tune_that_did_not_learn_its_tray_is_warned_about_with_the_remedy(cli, tmp_path, unseen_look):
    stdout, metrics = _tune(cli, unseen_look, tmp_path / "still.pt", "--lr", "1e-7", "--epochs", "1")  # hardly moves
    assert metrics["init"]["corrected_right_after"] < 0.8
    assert FIT_WARNING in stdout and "try --bn-stats update" in stdout
    stdout, _ = _tune(cli, unseen_look, tmp_path / "still2.pt", "--lr", "1e-7", "--epochs", "1", "--bn-stats", "update")
    assert FIT_WARNING in stdout and "more --epochs" in stdout and "--bn-stats update" not in stdout


@pytest.mark.slow
def test_fine_tune_with_updated_batch_norm_learns_a_look_that_moves_the_whole_picture(cli, tmp_path, unseen_look):
    """`--bn-stats update`, the remedy the warning names: that look's other trays get much better (0.18 -> 0.54-0.72
    over five seeds here), and the standard look pays for it (0.93 -> 0.73-0.84), which is why it is not the default."""
    tuned = tmp_path / "updated.pt"
    _, metrics = _tune(cli, unseen_look, tuned, "--bn-stats", "update")
    assert not metrics["train_config"]["keep_bn_stats"]
    before, after = _accuracy(cli, unseen_look["model"], unseen_look["pale"]), _accuracy(cli, tuned, unseen_look["pale"])
    print(f"pale look {before:.3f} -> {after:.3f}")
    assert after >= before + 0.25
    assert metrics["init"]["corrected_right_after"] > metrics["init"]["corrected_right_before"]
