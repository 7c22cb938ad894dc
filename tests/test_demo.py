"""`cullreplant demo` as a user runs it: the emulator as its own process, the host, the summary scripts read."""

from __future__ import annotations

import json

import pytest

TOTAL_KEYS = {"trays", "cells", "truth", "predicted", "classification_accuracy_pct", "culled", "replanted", "not_culled",
              "replant_failed", "Q1_pct", "Q2_pct", "Q_pct", "Q_verified_pct", "H_pct", "cycle_s_mean", "tray_s_mean",
              "good_replacements", "job_s", "work_s", "good_per_hour", "trays_by_status"}
CLASSES = {"empty", "weak", "healthy"}


@pytest.mark.slow
def test_headless_demo_prints_the_documented_summary(cli, tmp_path):
    result = cli("demo", "--headless", "--trays", "2", "--tray", "21", "--speed-factor", "10", "--seed", "3", "--json",
                 "--workdir", str(tmp_path), timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(result.stdout)
    totals = summary["totals"]
    assert set(totals) == TOTAL_KEYS
    assert totals["trays"] == 2 and len(summary["trays"]) == 2 and totals["cells"] == 42
    assert totals["trays_by_status"] == {"done": 2}
    assert totals["good_per_hour"] == pytest.approx(totals["good_replacements"] / totals["work_s"] * 3600)
    for tray in summary["trays"]:
        assert (TOTAL_KEYS - {"trays", "good_per_hour", "trays_by_status"}) <= set(tray)
        # its true end and the PLC's working parameters its job ran with (issue 14)
        assert tray["status"] == "done" and tray["close_reason"] is None and tray["parameters"]["picking_depth_mm"] > 0
        assert tray["good_replacements"] <= tray["culled"] + tray["not_culled"] and tray["work_s"] >= tray["job_s"] >= 0
        assert set(tray["truth"]) == CLASSES and sum(tray["truth"].values()) == tray["cells"] == 21
        assert sum(tray["predicted"].values()) == 21
        # the paper's counts hold together: S = culled + not culled, replanted = culled - replant failures
        assert tray["replanted"] == tray["culled"] - tray["replant_failed"]
        s = tray["culled"] + tray["not_culled"]
        assert s == tray["truth"]["empty"] + tray["truth"]["weak"]
        if s:
            assert tray["Q_pct"] == pytest.approx(100 * (s - tray["not_culled"] - tray["replant_failed"]) / s)
            assert tray["Q_verified_pct"] >= tray["Q_pct"] - 1e-9 or tray["rounds"] > 1
    assert totals["truth"] == {k: sum(t["truth"][k] for t in summary["trays"]) for k in CLASSES}
    assert totals["classification_accuracy_pct"] >= 90
    # the host's own records of the run are in the work folder
    assert (tmp_path / "records.db").exists() and (tmp_path / "emulator.log").exists()


def test_a_second_demo_in_the_same_records_names_its_trays_by_their_record_numbers(cli, tmp_path):
    """The records go on from the first run (the dashboard's statistics keep every tray): the second run's progress
    line and its summary table name the same tray, number 2, and the count of this run apart."""
    args = ("demo", "--headless", "--trays", "1", "--tray", "21", "--speed-factor", "0", "--seed", "3",
            "--workdir", str(tmp_path))
    first = cli(*args, timeout=300)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "demo: tray 1 done (1/1 this run)" in first.stdout and "earlier runs" not in first.stdout
    second = cli(*args, timeout=300)
    assert second.returncode == 0, second.stderr[-3000:]
    assert "they hold 1 tray of earlier runs: this run's are numbered from 2" in second.stdout
    assert "demo: tray 2 done (1/1 this run)" in second.stdout
    table = second.stdout.split(" tray cells", 1)[1].splitlines()
    assert table[1].split()[0] == "2" and "total: 1 trays" in second.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["--trays", "-1"], "--trays -1"),
        (["--headless"], "--headless needs --trays N"),
        (["--headless", "--trays", "1", "--tray", "51"], "no preset with 51 holes"),
        (["--headless", "--scenario", "nope.toml"], "scenario nope.toml: file not found"),
    ],
)
def test_demo_refuses_bad_input_in_one_line(cli, args, message):
    result = cli("demo", *args, timeout=120)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr


def test_demo_refuses_a_bad_scenario_entry_before_starting_anything(cli, tmp_path):
    scenario = tmp_path / "shift.toml"
    scenario.write_text('[[tray]]\nspec = "21"\n[[operator]]\nat_s = 5\naction = "home"\n[[operator]]\nat_s = 9\naction = "jump"\n')
    result = cli("demo", "--headless", "--scenario", str(scenario), "--workdir", str(tmp_path / "w"), timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert f"scenario {scenario}: operator[1].action = 'jump': one of estop" in result.stderr
    assert not (tmp_path / "w" / "emulator.log").exists()  # refused before the emulator was started


def test_the_demos_work_time_is_plc_seconds_and_a_modelled_reimage_per_round():
    """work_s must not move with the CPU load: the cells' PLC cycle times of every round plus one modelled
    re-image per job round, never the host's wall-clock re-imaging (verify_s) nor a wait for a supply swap."""
    from types import SimpleNamespace

    from core.config import load_config
    from core.operating_point import DEFAULT_REIMAGE_S
    from cullreplant.commands.demo import _plc_work_s, modelled_reimage_s

    ops = {7: [SimpleNamespace(cycle_s=4.5), SimpleNamespace(cycle_s=4.25), SimpleNamespace(cycle_s=None)], 8: []}
    records = SimpleNamespace(operations=lambda tray_id: ops[tray_id])
    worked = _plc_work_s(records, {"tray_id": 7, "rounds": 2, "verify_s": 99.0, "work_s": 500.0}, 1.5)
    assert worked == {"job_s": 8.75, "reimages": 2, "work_s": 8.75 + 2 * 1.5}
    assert _plc_work_s(records, {"tray_id": 8, "rounds": 0}, 1.5)["work_s"] == 0  # never worked: no re-image either
    assert modelled_reimage_s(load_config()) == DEFAULT_REIMAGE_S
    assert modelled_reimage_s(load_config(overrides={"cull": {"verify_rounds": 0}})) == 0.0


def test_the_rate_leaves_out_a_tray_still_open_when_the_demo_stopped():
    """Ctrl-C mid-job: the open tray's cells made right so far are in the world's truth, its job's cycle times not yet
    in the records; counting the first without the second gave 998 good replacements an hour where the closed tray ran 800."""
    from cullreplant.commands.demo import _totals

    def row(status, good, work_s):
        return {"status": status, "good_replacements": good, "work_s": work_s, "job_s": work_s, "cells": 50,
                "classification_accuracy_pct": 100.0, "truth": dict.fromkeys(CLASSES, 0), "predicted": dict.fromkeys(CLASSES, 0),
                "culled": good, "replanted": good, "not_culled": 0, "replant_failed": 0, "Q1_pct": None, "Q2_pct": None,
                "Q_pct": None, "Q_verified_pct": None, "H_pct": None, "cycle_s_mean": None, "tray_s_mean": None}

    totals = _totals([row("done", 8, 36.0), row("open", 2, 0.0)])
    assert totals["good_replacements"] == 10 and totals["work_s"] == 36.0  # every tray's counts still summed
    assert totals["good_per_hour"] == pytest.approx(8 / 36.0 * 3600)
    assert _totals([row("open", 2, 0.0)])["good_per_hour"] is None
