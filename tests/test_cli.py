"""The command line as a user meets it: in a fresh process, reading what it prints."""

import json

import pytest

REQUIRED = ["demo", "emulator", "host", "web", "classify", "dataset", "train", "eval", "tray", "pick-model",
            "protocol", "conveyor", "passwd", "bench", "config"]


def test_help_lists_every_subcommand(cli):
    result = cli("--help")
    assert result.returncode == 0
    for name in REQUIRED:
        assert f"    {name}" in result.stdout, name


def test_tray_json_has_the_documented_keys(cli):
    result = cli("tray", "50", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["tray"]["rows"] == 5 and data["tray"]["cols"] == 10
    assert data["tray"]["pitch_x_mm"] == pytest.approx(52.0) and data["tray"]["pitch_y_mm"] == pytest.approx(52.0)
    assert len(data["cells"]) == 50
    first, last = data["cells"][0], data["cells"][-1]
    assert first == {"row": 1, "col": 1, "index": 0, "x_mm": pytest.approx(36.0), "y_mm": pytest.approx(36.0)}
    assert (last["row"], last["col"], last["index"]) == (5, 10, 49)
    assert "machine_x_mm" not in first


def test_tray_teach_gives_machine_coordinates(cli):
    result = cli("tray", "21", "--teach", "100,100", "400,110", "95,260", "--json")
    assert result.returncode == 0, result.stderr
    cells = {(c["row"], c["col"]): c for c in json.loads(result.stdout)["cells"]}
    assert (cells[1, 1]["machine_x_mm"], cells[1, 1]["machine_y_mm"]) == (100, 100)
    assert (cells[1, 7]["machine_x_mm"], cells[1, 7]["machine_y_mm"]) == (400, 110)
    # eq. 6 at (3,7): x11 + (x1N - x11) + (xM1 - x11)
    assert cells[3, 7]["machine_x_mm"] == pytest.approx(100 + 300 - 5)
    assert cells[3, 7]["machine_y_mm"] == pytest.approx(100 + 10 + 160)


def test_tray_from_configured_station(cli):
    result = cli("tray", "50", "--station", "work_station", "--json")
    cells = json.loads(result.stdout)["cells"]
    assert (cells[0]["machine_x_mm"], cells[0]["machine_y_mm"]) == (pytest.approx(736.0), pytest.approx(146.0))


@pytest.mark.parametrize(
    "args, message",
    [
        (["tray", "51"], "cullreplant tray: tray '51': no preset with 51 holes"),
        (["tray", "50", "--teach", "1,2", "3", "4,5"], "--teach point 2: expected X,Y in mm"),
        (["tray", "50", "--teach", "0,0", "100,0", "50,0"], "collinear"),
        (["config", "--check", "/nonexistent.toml"], "config /nonexistent.toml: file not found"),
    ],
)
def test_bad_input_is_one_clear_line(cli, args, message):
    result = cli(*args)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""


def test_config_show_is_a_valid_file(cli, tmp_path):
    shown = cli("config", "--show")
    assert shown.returncode == 0
    path = tmp_path / "shown.toml"
    path.write_text(shown.stdout)
    checked = cli("config", "--check", str(path))
    assert checked.returncode == 0 and "ok" in checked.stdout


def test_config_check_reports_the_bad_key(cli, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[pick]\npicking_depth_mm = 400\n")
    result = cli("config", "--check", str(path))
    assert result.returncode == 2
    assert "pick.picking_depth_mm = 400 is out of range: allowed 5 .. 100 mm" in result.stderr
