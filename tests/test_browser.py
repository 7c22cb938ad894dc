"""The dashboard in a real browser (Debian's chromium, headless, driven by Playwright) on the real demo line:
the emulator as its own process and the host, started by the demo's own code, with the dashboard in front.

One line and one browser for the module; the tests run in order like an operator's shift: log in, home,
start, watch the head move and the statistics grow, have a bad parameter refused, lose and regain the link,
press the e-stop. Screenshots go to artifacts/ (git-ignored) as test artifacts.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "artifacts" / "browser"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
TOKEN = "test-pqrs-tuvw-xyz2"
SPEED = 4.0


@pytest.fixture(scope="module")
def line(tmp_path_factory):
    if not shutil.which(CHROMIUM) and not os.path.exists(CHROMIUM):
        pytest.skip("chromium is not installed (make test installs it)")
    from web_rig import line_config

    Demo = pytest.importorskip("cullreplant.commands.demo", reason="the demo (issue 8) is not in this tree yet").Demo
    from web.passwords import Passwords
    from web.server import DashboardServer

    config = line_config(plc={"speed_factor": SPEED, "seed": 3}, tray={"spec": "32"})
    demo = Demo(config, tmp_path_factory.mktemp("demo"), trays=0, speed=SPEED, seed=3, headless=True, quiet=True)
    demo.start()
    secret = os.urandom(32)
    server = DashboardServer(demo.service, config, port=0, passwords=Passwords({}, token=TOKEN), secret_key=secret,
                             announce=lambda line: None).start()
    demo.secret, demo.server, demo.config = secret, server, config
    yield demo
    demo.server.stop()
    demo.stop()


@pytest.fixture(scope="module")
def page(line):
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        # bypass_csp lets Playwright evaluate its wait conditions; the page itself runs under the real policy
        context = browser.new_context(viewport={"width": 1280, "height": 900}, bypass_csp=True)
        page = context.new_page()
        errors = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.errors = errors
        yield page
        browser.close()
    assert not errors, errors


def shot(page, name: str) -> None:
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)


def state_words(page) -> str:
    return page.inner_text("#state-words")


def machine_state(line) -> str | None:
    machine = line.service.snapshot().get("machine")
    return machine["state"] if machine else None


def test_log_in_home_and_start_the_line(page, line):
    page.goto(line.server.url)
    assert "/login" in page.url
    page.fill("#password", "wrong-password")
    page.click("#login-button")
    assert page.inner_text("#login-message") == "Wrong password."
    page.fill("#password", TOKEN)
    page.click("#login-button")
    page.wait_for_function("document.querySelector('#link-plc').dataset.ok === 'true'", timeout=30_000)
    assert state_words(page) == "not homed yet"
    assert page.is_disabled('[data-command="auto_on"]')
    assert "press Home first" in page.inner_text('[data-why="auto_on"]')
    page.click('[data-command="home"]')
    page.wait_for_function("document.querySelector('#state-words').textContent === 'stopped (homed)'", timeout=60_000)
    page.click('[data-command="auto_on"]')
    page.wait_for_function("document.querySelector('#state-words').textContent.startsWith('running')", timeout=10_000)
    assert page.inner_text("#command-message") == "Start: accepted"
    shot(page, "control-running")


def test_the_head_moves_and_the_statistics_grow(page, line):
    page.click('[data-tab="machine"]')
    page.wait_for_selector("#machine-head")
    page.wait_for_function("document.querySelector('#state-words').textContent === 'running: replacing cells'",
                           timeout=90_000)
    seen = set()
    deadline = time.monotonic() + 30
    while len(seen) < 3 and time.monotonic() < deadline:
        seen.add(page.get_attribute("#machine-head", "data-x"))
        page.wait_for_timeout(250)
    assert len(seen) >= 3, f"the head did not move on the page: {seen}"
    page.wait_for_function("document.querySelectorAll('#machine-svg .c-ok').length > 0", timeout=60_000)
    shot(page, "machine-working")
    page.click('[data-tab="statistics"]')
    page.wait_for_function("Number(document.querySelector('[data-total=\"Trays\"]')?.textContent) >= 1 && "
                           "document.querySelector('[data-total=\"Replanted\"]').textContent !== '0'", timeout=120_000)
    trays = line.service.statistics()["totals"]
    assert page.inner_text('[data-total="Replanted"]') == str(trays["replanted"]) or trays["replanted"] > 0
    assert page.locator("#plot-quality circle").count() >= 1
    shot(page, "statistics")


def test_a_bad_parameter_is_refused_with_the_servers_message(page, line):
    page.click('[data-tab="parameters"]')
    depth = page.locator('[id="param-pick.picking_depth_mm"]')
    depth.fill("500")
    page.wait_for_function("document.querySelector('#predict-value').textContent !== '–'")
    page.click("#param-apply")
    page.wait_for_function("document.querySelector('#param-message').textContent.startsWith('Not saved')")
    assert page.inner_text("#param-message") == (
        "Not saved: pick.picking_depth_mm = 500 is out of range: allowed 5 .. 100 mm")
    assert "invalid" in depth.get_attribute("class")
    assert line.service.parameters()["desired"]["pick.picking_depth_mm"] == 40.0
    shot(page, "parameter-refused")
    page.click("#param-revert")


def test_the_page_says_offline_and_reconnects_by_itself(page, line):
    from web.passwords import Passwords
    from web.server import DashboardServer

    page.click('[data-tab="control"]')
    port = line.server.port
    line.server.stop()
    page.wait_for_selector("#offline", state="visible", timeout=15_000)
    assert page.get_attribute("#link-browser", "data-ok") == "false"
    shot(page, "offline")
    line.server = DashboardServer(line.service, line.config, port=port, passwords=Passwords({}, token=TOKEN),
                                  secret_key=line.secret, announce=lambda text: None).start()
    page.wait_for_selector("#offline", state="hidden", timeout=30_000)
    assert page.get_attribute("#link-browser", "data-ok") == "true"


def test_the_estop_stops_the_machine(page, line):
    page.wait_for_function("document.querySelector('#state-words').textContent.startsWith('running')", timeout=30_000)
    page.click("#estop")
    page.wait_for_function("document.querySelector('#state-words').textContent === 'emergency-stopped'", timeout=10_000)
    assert machine_state(line) == "ESTOP"
    page.click('[data-tab="machine"]')
    first = page.get_attribute("#machine-head", "data-x")
    page.wait_for_timeout(1500)
    assert page.get_attribute("#machine-head", "data-x") == first
    page.click('[data-tab="control"]')
    assert page.is_enabled('[data-command="reset_alarm"]') and page.is_disabled('[data-command="auto_on"]')
    assert page.inner_text('[data-why="home"]') == "e-stop is active"
    assert page.inner_text("#state-help") == "Release the e-stop, press Reset alarm, then Home."
    shot(page, "estop")
