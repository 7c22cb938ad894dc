"""`cullreplant conveyor --rules` as an integrator reads it."""

import json

from conveyor.rules import EVENT_RULES, MOTION_RULES


def test_rules_text_lists_every_rule_with_its_alarm(cli):
    result = cli("conveyor", "--rules")
    assert result.returncode == 0, result.stderr
    for rule in (*EVENT_RULES, *MOTION_RULES):
        assert f"  {rule.id}" in result.stdout
    assert "S1_HELD  -> SENSOR1_STUCK" in result.stdout
    assert "sensor2_mm 1680" in result.stdout


def test_rules_json_follows_the_configuration(cli, tmp_path):
    path = tmp_path / "line.toml"
    path.write_text("[conveyor]\nsensor2_mm = 1600\n")
    result = cli("conveyor", "--rules", "--format", "json", "--config", str(path))
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["figures"]["sensor2_mm"] == 1600
    assert [r["id"] for r in data["rules"]] == [r.id for r in EVENT_RULES] + [r.id for r in MOTION_RULES]


def test_a_line_that_cannot_stop_on_the_mark_is_refused(cli, tmp_path):
    path = tmp_path / "line.toml"
    path.write_text("[conveyor]\ncreep_speed_mm_s = 0\n")
    result = cli("conveyor", "--rules", "--config", str(path))
    assert result.returncode == 2
    assert "a stop from 150 mm/s needs" in result.stderr and "Traceback" not in result.stderr


def test_docs_carry_the_rule_tables_as_printed(cli):
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "conveyor.md").read_text()
    printed = cli("conveyor", "--rules", "--format", "markdown").stdout
    between = doc.split("<!-- rules:begin -->\n", 1)[1].split("<!-- rules:end -->", 1)[0]
    assert between == printed, "docs/conveyor.md is out of date: paste `cullreplant conveyor --rules --format markdown`"
