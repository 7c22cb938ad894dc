"""The dashboard's parts that need no host: passwords, the login limiter, the button table, the machine layout."""

from __future__ import annotations

import math
import os
import stat
import subprocess
import sys

import pytest

from core.config import load_config
from web.controls import HOST_ONLY, controls
from web.layout import machine_layout
from web.passwords import PasswordError, Passwords, read_hashes, set_password
from web.ratelimit import LoginLimiter


# --- passwords -------------------------------------------------------------------------------
def test_passwords_are_stored_hashed_private_and_per_role(tmp_path):
    path = tmp_path / "var" / "web_password"
    set_password(path, "operator", "seedlings-first")
    set_password(path, "viewer", "only-watching")
    text = path.read_text()
    assert "seedlings-first" not in text and "only-watching" not in text
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    hashes = read_hashes(path)
    assert set(hashes) == {"operator", "viewer"} and hashes["operator"].startswith("scrypt:")
    passwords = Passwords.from_file(path)
    assert passwords.token is None
    assert passwords.role_for("seedlings-first") == "operator"
    assert passwords.role_for("only-watching") == "viewer"
    assert passwords.role_for("seedlings-firs") is None and passwords.role_for("") is None
    set_password(path, "operator", None)
    assert Passwords.from_file(path).token is not None  # no operator password: a start-up token again
    assert set(read_hashes(path)) == {"viewer"}


def test_no_password_file_means_a_random_token():
    first, second = Passwords.from_file("/nonexistent/web_password"), Passwords.from_file("/nonexistent/web_password")
    assert first.token and second.token and first.token != second.token
    assert first.role_for(first.token) == "operator" and first.role_for(second.token) is None


def test_the_start_up_token_opens_one_session_only():
    passwords = Passwords({}, token="abcd-efgh-jkmn-pqrs")
    assert passwords.role_for("abcd-efgh-jkmn-pqrs") == "operator"
    assert passwords.role_for("abcd-efgh-jkmn-pqrs") is None and passwords.token is None  # spent


@pytest.mark.parametrize("password, words", [("short", "at least 8"), (" padded-password ", "spaces")])
def test_weak_passwords_are_refused(tmp_path, password, words):
    with pytest.raises(PasswordError, match=words):
        set_password(tmp_path / "pw", "operator", password)
    assert not (tmp_path / "pw").exists()


def test_a_damaged_password_file_is_named(tmp_path):
    path = tmp_path / "pw"
    path.write_text("admin:plain-text\n")
    with pytest.raises(PasswordError, match=r"pw, line 1: expected ROLE:HASH"):
        read_hashes(path)


def passwd(*args: str, stdin: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cullreplant", "passwd", *args], input=stdin, capture_output=True,
                          text=True, timeout=60)


def test_passwd_command_sets_the_hash(tmp_path):
    path = tmp_path / "pw"
    done = passwd("--file", str(path), "--stdin", stdin="nursery-2024\n")
    assert done.returncode == 0, done.stderr
    assert Passwords.from_file(path).role_for("nursery-2024") == "operator"
    short = passwd("--file", str(path), "--role", "viewer", "--stdin", stdin="abc\n")
    assert short.returncode == 2 and short.stderr.strip() == "cullreplant passwd: a password needs at least 8 characters"
    assert set(read_hashes(path)) == {"operator"}


# --- login limiter ---------------------------------------------------------------------------
def test_wrong_passwords_lock_an_address_then_age_out():
    now = [0.0]
    limiter = LoginLimiter(3, 60.0, clock=lambda: now[0])
    for t in (0.0, 10.0, 20.0):
        now[0] = t
        assert limiter.retry_after_s("a") == 0
        limiter.failed("a")
    assert limiter.retry_after_s("a") == pytest.approx(40.0)  # the first failure ages out at 60 s
    assert limiter.retry_after_s("b") == 0  # another address is not locked by a's failures
    now[0] = 60.0
    assert limiter.retry_after_s("a") == 0
    limiter.failed("a")
    assert limiter.retry_after_s("a") == pytest.approx(10.0)
    limiter.succeeded("a")
    assert limiter.retry_after_s("a") == 0


def test_many_addresses_together_are_limited_too():
    now = [0.0]
    limiter = LoginLimiter(2, 30.0, clock=lambda: now[0])
    for n in range(20):
        limiter.failed(f"10.0.0.{n}")
    assert limiter.retry_after_s("10.0.1.1") > 0


# --- buttons ---------------------------------------------------------------------------------
def snapshot(state, *, plc_ok=True, tray=None):
    return {"machine": {"state": state}, "links": {"plc": {"ok": plc_ok}}, "tray": tray}


def test_buttons_follow_the_machine_state_and_say_why():
    boot = controls(snapshot("BOOT"))
    assert boot["home"]["enabled"] and not boot["auto_on"]["enabled"]
    assert boot["auto_on"]["why"] == "not homed: press Home first"
    idle = controls(snapshot("IDLE"))
    assert idle["auto_on"]["enabled"] and idle["manual_on"]["enabled"] and not idle["jog"]["enabled"]
    assert idle["pause"]["why"] == "only when running"
    working = controls(snapshot("AUTO_WORKING"))
    assert working["pause"]["enabled"] and working["stop"]["enabled"] and not working["home"]["enabled"]
    estop = controls(snapshot("ESTOP"))
    assert estop["reset_alarm"]["enabled"] and not estop["supply_replaced"]["enabled"]
    assert estop["home"]["why"] == estop["supply_replaced"]["why"] == "e-stop is active"
    alarm = controls(snapshot("ALARM"))
    assert alarm["supply_replaced"]["enabled"] and alarm["auto_off"]["why"] == "an alarm is active"


@pytest.mark.parametrize("homed", [True, False])
def test_a_button_is_enabled_exactly_when_the_plc_would_take_its_command(homed):
    """The page and the PLC read one rule table (core/contract/commands.py): no state where they disagree."""
    from core.contract.vocabulary import Command, CommandResult, State
    from plc_emulator.states import check_command

    for state in State:
        machine = {"state": state.name, "homed": homed}
        buttons = controls({"machine": machine, "links": {"plc": {"ok": True}}, "tray": {"phase": "starting"}})
        assert set(buttons) - set(HOST_ONLY) == {c.name.lower() for c in Command} - {"none"}
        for name, button in buttons.items():
            if name in HOST_ONLY:
                continue
            result, _ = check_command(Command[name.upper()], state, homed=homed)
            assert button["enabled"] == (result == CommandResult.ACCEPTED), (state.name, name, button)
            assert button["enabled"] or button["why"], (state.name, name)


def test_reasons_say_what_to_do_instead():
    running = controls(snapshot("AUTO_WORKING"))
    assert running["auto_on"]["why"] == "already running"
    assert running["home"]["why"] == "only when stopped (press Stop after this tray)"
    assert controls(snapshot("MANUAL"))["auto_on"]["why"] == "leave manual mode first"
    assert controls(snapshot("IDLE"))["reset_alarm"]["why"] == "no alarm to reset"
    assert controls(snapshot("HOMING"))["auto_on"]["why"] == "wait: the machine is homing"
    assert controls(snapshot("AUTO_WAIT_TRAY"))["start_job"]["why"] == "no tray at the work station"
    # an alarm that lost the position: the alarm comes first, as in the PLC
    lost = controls({"machine": {"state": "ALARM", "homed": False}, "links": {"plc": {"ok": True}}})
    assert lost["auto_on"]["why"] == "an alarm is active" and lost["reset_alarm"]["enabled"]


def test_send_job_again_only_when_the_host_holds_a_job_back():
    assert not controls(snapshot("AUTO_WAIT_JOB", tray={"phase": "running"}))["start_job"]["enabled"]
    assert controls(snapshot("AUTO_WAIT_JOB", tray={"phase": "starting"}))["start_job"]["enabled"]


def test_with_the_controller_lost_the_state_is_not_the_last_one_read():
    from web.api import decorated

    offline = decorated(snapshot("AUTO_WORKING", plc_ok=False))
    assert offline["state_text"]["words"] == "unknown (no connection)"
    assert decorated(snapshot("AUTO_WORKING"))["state_text"]["words"] != offline["state_text"]["words"]


def test_a_tray_whose_job_was_cut_can_be_finished_now_or_let_pass():
    cut = controls(snapshot("AUTO_WAIT_JOB", tray={"phase": "interrupted"}))
    assert cut["start_job"]["enabled"] and cut["let_pass"]["enabled"]
    running = controls(snapshot("AUTO_WORKING", tray={"phase": "running"}))
    assert not running["let_pass"]["enabled"] and running["let_pass"]["why"] == "no tray has its job cut off"


def test_without_the_plc_only_the_estop_stays_enabled():
    for snap in (snapshot("IDLE", plc_ok=False), {"machine": None, "links": {"plc": {"ok": False}}}):
        buttons = controls(snap)
        assert [name for name, b in buttons.items() if b["enabled"]] == ["estop"]
        assert buttons["home"]["why"] == "no connection to the machine's controller (PLC)"


# --- machine layout --------------------------------------------------------------------------
def test_layout_places_the_trays_where_the_stations_put_them():
    config = load_config()
    layout = machine_layout(config, "72")
    spec = config.tray.tray_spec("72")
    work, supply = layout["work"], layout["supply"]
    assert (work["rows"], work["cols"]) == (6, 12) and len(work["cells_mm"]) == 72
    frame = config.work_station.frame(spec, config.tray)
    centre = [sum(p[i] for p in work["cells_mm"][0]) / 4 for i in (0, 1)]
    assert centre == pytest.approx(list(frame.machine_xy(1, 1)), abs=0.02)
    ox, oy = config.work_station.origin_x_mm, config.work_station.origin_y_mm
    assert work["outline_mm"] == [[ox, oy], [ox + 540, oy], [ox + 540, oy + 280], [ox, oy + 280]]
    # the supply tray is turned 90 deg: its long side runs along machine Y
    xs = [p[0] for p in supply["outline_mm"]]
    ys = [p[1] for p in supply["outline_mm"]]
    assert max(xs) - min(xs) == pytest.approx(280) and max(ys) - min(ys) == pytest.approx(540)
    last = supply["cells_mm"][-1]
    edge = math.dist(last[0], last[1])
    assert edge == pytest.approx(spec.cell_top_x_mm, rel=1e-3)


# --- the server -------------------------------------------------------------------------------
def test_a_taken_dashboard_port_is_one_line_naming_the_address_and_the_option(tmp_path):
    """werkzeug alone prints a paragraph and exits the process; the dashboard must raise our UserError instead."""
    import socket

    from core.errors import UserError
    from web.server import DashboardServer

    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    try:
        server = DashboardServer(object(), load_config(), port=port, passwords=Passwords.from_file(tmp_path / "pw"),
                                 announce=lambda line: None)
        with pytest.raises(UserError, match=rf"dashboard 127\.0\.0\.1:{port}: port already in use \(set web\.port"):
            server.start()
        free = DashboardServer(object(), load_config(), port=0, passwords=Passwords.from_file(tmp_path / "pw"),
                               announce=lambda line: None).start()
        try:
            assert free.port not in (0, port) and free.url.endswith(f":{free.port}/")
        finally:
            free.stop()
    finally:
        taken.close()
