"""Scenario [[operator]] entries (issue 14): parsed and checked at load, each refusal naming file, entry and key.

conveyor only describes them; cullreplant.scripted_operator performs them (tests/test_demo_scenarios.py).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from conveyor.scenario import OPERATOR_ACTIONS, ScenarioError, load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "conveyor" / "scenarios"


def test_operator_entries_are_read_in_time_order_with_their_conditions():
    scenario = load_scenario("shift.toml", text="""
[[operator]]
at_s = 120
action = "set"
values = { "pick.picking_depth_mm" = 38 }

[[operator]]
at_s = 30
action = "estop"
when = "AUTO_WORKING"
cells_done = 2

[[operator]]
at_s = 30
action = "reset_alarm"
""")
    first, second, third = scenario.operators
    assert (first.action, first.at_s, first.when, first.cells_done) == ("estop", 30.0, "AUTO_WORKING", 2)
    assert second.action == "reset_alarm" and second.label == "operator[2]"  # file order among equal times
    assert third.values == (("pick.picking_depth_mm", 38),)
    assert "pick.picking_depth_mm = 38" in third.describe()


def test_every_dashboard_action_is_accepted():
    text = "\n".join(f'[[operator]]\nat_s = {i}\naction = "{a}"' + ('\nvalues = { "pick.safe_height_mm" = 12 }' if a == "set" else "")
                     for i, a in enumerate(OPERATOR_ACTIONS))
    assert [o.action for o in load_scenario("all.toml", text=text).operators] == list(OPERATOR_ACTIONS)


@pytest.mark.parametrize("entry, message", [
    ('at_s = 1\naction = "jump"', "operator[0].action = 'jump': one of estop, reset_alarm"),
    ('action = "home"', "operator[0].at_s must be a time >= 0 s"),
    ('at_s = -2\naction = "home"', "operator[0].at_s must be a time >= 0 s"),
    ('at_s = 1\naction = "home"\nwhen = "RUNNING"', "operator[0].when = 'RUNNING': a PLC state, one of BOOT"),
    ('at_s = 1\naction = "estop"\ncells_done = 2', "operator[0].cells_done needs when = \"AUTO_WORKING\""),
    ('at_s = 1\naction = "estop"\nwhen = "AUTO_WORKING"\ncells_done = 1.5', "operator[0].cells_done must be a whole number"),
    ('at_s = 1\naction = "home"\nspeed = 3', "operator[0]: unknown key 'speed'; keys: at_s, action"),
    ('at_s = 1\naction = "set"', "operator[0]: action \"set\" needs values"),
    ('at_s = 1\naction = "home"\nvalues = { "pick.picking_depth_mm" = 38 }', "operator[0].values: only action \"set\" takes values"),
    ('at_s = 1\naction = "set"\nvalues = { "pick.picking_depth_mm" = 900 }', "operator[0].values: pick.picking_depth_mm = 900 is out of range"),
    ('at_s = 1\naction = "set"\nvalues = { "pick.depth" = 38 }', "operator[0].values: unknown key 'pick.depth'"),
    ('at_s = 1\naction = "set"\nvalues = { "depth" = 38 }', "operator[0].values: 'depth' is not a configuration key"),
])
def test_a_bad_operator_entry_is_refused_naming_file_entry_and_key(entry, message):
    with pytest.raises(ScenarioError) as refused:
        load_scenario("shift.toml", text=f"[[operator]]\n{entry}\n")
    assert str(refused.value).startswith("scenario shift.toml: ") and message in str(refused.value)


def test_fault_entries_keep_working_beside_operator_entries():
    scenario = load_scenario("mixed.toml", text='[[fault]]\nat_s = 5\nsensor1 = "dead"\n[[operator]]\nat_s = 1\naction = "pause"\n')
    assert scenario.faults == ((5.0, "sensor1", "dead"),) and scenario.operators[0].action == "pause"


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.name)
def test_the_shipped_scenarios_load(path):
    from plc_emulator.bench_faults import PLC_FAULTS

    scenario = load_scenario(path, extra_faults={n: f.check for n, f in PLC_FAULTS.items()})
    assert scenario.tray_count >= 1 or scenario.source.trays == 0
