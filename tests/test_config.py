"""The machine configuration: defaults from the paper, refusals a user can act on."""

import tomllib
from pathlib import Path

import pytest

from core.config import PAPER_PROFILE_TOML, MachineConfig, load_config, options
from core.typedconfig import ConfigError


def write(tmp_path, text: str):
    path = tmp_path / "machine.toml"
    path.write_text(text)
    return path


def test_defaults_are_the_papers_machine():
    cfg = load_config()
    assert (cfg.axes.x.stroke_mm, cfg.axes.y.stroke_mm, cfg.axes.z.stroke_mm) == (1700, 500, 450)
    # working speeds and depth: plan-speeds' best for the 50-hole tray; the paper's optimum is examples/paper-2023.toml
    assert (cfg.axes.x.working_speed_mm_s, cfg.axes.z.working_speed_mm_s, cfg.pick.picking_depth_mm) == (340, 210, 41)
    assert (cfg.pick.cull_retries, cfg.pick.replant_retries) == (1, 1)  # in-job retries; the paper's single pass below
    paper = load_config(PAPER_PROFILE_TOML)
    assert (paper.axes.x.working_speed_mm_s, paper.axes.y.working_speed_mm_s, paper.axes.z.working_speed_mm_s) == (230, 230, 130)
    assert (paper.pick.picking_depth_mm, paper.plc.motion, paper.cull.supply_order) == (40, "sequential", "row-major")
    assert (paper.pick.cull_retries, paper.pick.replant_retries) == (0, 0)
    assert cfg.axes.x.max_speed_mm_s == 3000 and cfg.axes.x.step_angle_deg == 1.8
    assert cfg.pick.substrate_moisture_pct == 61
    assert cfg.cull.classes == ("empty", "weak")
    assert cfg.bus.word_order == "big" and cfg.bus.unit_id == 1
    assert cfg.web.bind == "127.0.0.1"
    # 1.8 deg, 16 microsteps, 60 mm per revolution
    assert cfg.axes.x.steps_per_mm == pytest.approx(200 * 16 / 60)


def test_file_overrides_only_what_it_names(tmp_path):
    cfg = load_config(write(tmp_path, "[axes.x]\nworking_speed_mm_s = 300\n[cull]\nclasses = ['empty']\n"))
    assert cfg.axes.x.working_speed_mm_s == 300.0
    assert cfg.axes.x.stroke_mm == 1700 and cfg.axes.y.working_speed_mm_s == load_config().axes.y.working_speed_mm_s
    assert cfg.cull.classes == ("empty",)


def test_show_output_loads_back_to_the_same_configuration(tmp_path):
    cfg = load_config(write(tmp_path, "[supply]\nteach = [[100.0, 150.0], [568.0, 150.0], [100.0, 358.0]]\n"))
    again = load_config(write(tmp_path, cfg.to_toml()))
    assert again == cfg
    assert tomllib.loads(cfg.to_toml())["supply"]["teach"][1] == [568.0, 150.0]


@pytest.mark.parametrize(
    "text, message",
    [
        ("[axes.x]\nstrok_mm = 1\n", "unknown key 'axes.x.strok_mm' (did you mean 'axes.x.stroke_mm'?); keys allowed in [axes.x]:"),
        ("[axess]\n", "unknown key 'axess' (did you mean 'axes'?)"),
        ("[axes.z]\nstroke_mm = 9000\n", "axes.z.stroke_mm = 9000 is out of range: allowed 10 .. 5000 mm"),
        ("[axes.x]\nstroke_mm = 'long'\n", "axes.x.stroke_mm must be a number (mm), got string 'long'"),
        ("[axes.x]\nmicrosteps = 3\n", "axes.x.microsteps = 3 is not allowed: choose one of 1, 2, 4, 8, 16, 32, 64, 128, 256"),
        ("[axes.x]\nmicrosteps = 1.5\n", "axes.x.microsteps must be a whole number, got number 1.5"),
        ("[web]\nport = true\n", "web.port must be a whole number, got boolean True"),
        ("[cull]\nclasses = ['empty', 'healthy']\n", "would discard the seedlings"),
        ("[cull]\nclasses = ['dead']\n", "unknown class 'dead'"),
        ("[tray]\nspec = '51'\n", "tray.spec = '51': tray '51': no preset with 51 holes"),
        ("[bus]\nmodbus_tcp = 'localhost'\n", "bus.modbus_tcp = 'localhost': expected HOST:PORT"),
        ("[axes.x]\nworking_speed_mm_s = 3000\ntravel_speed_mm_s = 3000\nmax_speed_mm_s = 500\n",
         "axes.x: working_speed_mm_s 3000 exceeds max_speed_mm_s 500"),
        ("[work_station]\norigin_x_mm = 1500\n", "work_station: cells span X 1536.0..2004.0"),
        ("[supply]\nteach = [[1.0, 2.0]]\n", "supply.teach = [[1.0, 2.0]]: give no points"),
        ("[supply]\nteach = [[100.0, 150.0], [200.0, 150.0], [300.0, 150.0]]\n", "supply.teach: taught points (1,1), (1,N) and (M,1) are collinear"),
        ("axes = 3\n", "axes must be a table [axes], got integer 3"),
        ("[conveyor]\nsensor1_mm = 1800\n", "conveyor: sensor1_mm (camera station) must come before sensor2_mm"),
    ],
)
def test_refusals_name_the_key_and_what_is_allowed(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert str(caught.value).startswith(f"config {path}: ")
    assert message in str(caught.value)


def test_missing_unreadable_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match=r"config .*nope.toml: file not found"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="is a folder"):
        load_config(tmp_path)
    with pytest.raises(ConfigError, match=r"not valid TOML: .*line 1"):
        load_config(write(tmp_path, "[axes.x\n"))


def test_every_option_is_documented_with_a_type():
    infos = options()
    assert len({i.key for i in infos}) == len(infos)
    for info in infos:
        assert info.type_name, info.key
        if info.type_name in ("number", "integer") and info.choices is None:
            assert info.min is not None and info.max is not None, f"{info.key} has no range"
    assert MachineConfig().validate() is None


def test_docs_configuration_is_generated_from_the_schema():

    from core.config_docs import render_markdown

    doc = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"
    assert doc.read_text() == render_markdown(), "docs/configuration.md is stale: run `cullreplant config --markdown > docs/configuration.md`"
