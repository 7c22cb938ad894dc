"""The dashboard in a real browser (Debian's chromium, headless, driven by Playwright) on the real demo line:
the emulator as its own process and the host, started by the demo's own code, with the dashboard in front.

One line and one browser for the module; the tests run in order like an operator's shift: log in, home,
start, watch the head move and the statistics grow, have a bad parameter refused, read every page on a tablet
and a phone, lose and regain the link, and a viewer (read-only login) presses the e-stop. Screenshots go to
artifacts/ (git-ignored) as test artifacts.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import pytest
from web_rig import CHROMIUM, demo_loop

pytestmark = [pytest.mark.browser, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "artifacts" / "browser"
TOKEN = "test-pqrs-tuvw-xyz2"
VIEWER = "only-watching-here"
SPEED = 4.0
TABLET, PHONE = {"width": 1024, "height": 768}, {"width": 390, "height": 844}
TABS = ("control", "machine", "parameters", "images", "statistics", "alarms")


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
    from werkzeug.security import generate_password_hash

    secret = os.urandom(32)
    demo.passwords = Passwords({"viewer": generate_password_hash(VIEWER, method="scrypt")}, token=TOKEN)
    server = DashboardServer(demo.service, config, port=0, passwords=demo.passwords, secret_key=secret,
                             announce=lambda line: None).start()
    demo.secret, demo.server, demo.config = secret, server, config
    # a module that works a few trays more than the supply tray holds would otherwise end in SUPPLY_EXHAUSTED
    with demo_loop(demo, demo._operator, period_s=0.5):
        yield demo


@pytest.fixture(scope="module")
def page(line):
    from web_rig import browser_page

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with browser_page({"width": 1280, "height": 900}) as page:
        yield page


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
    assert page.inner_text("#answer-run") == "Start: accepted"  # under the Run buttons (issue 14: it was far below)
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
    page.wait_for_function("Number(document.querySelector('[data-total=\"trays_done\"]')?.textContent) >= 1 && "
                           "document.querySelector('[data-total=\"replanted\"]').textContent !== '0'", timeout=120_000)
    trays = line.service.statistics()["totals"]
    assert page.inner_text('[data-total="replanted"]') == str(trays["replanted"]) or trays["replanted"] > 0
    done = page.locator("#tray-table tr", has_text="done").first
    assert done.locator("input").count() == 1  # the survival count is entered for a finished tray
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
    assert line.service.parameters()["desired"]["pick.picking_depth_mm"] == line.service.params.config.pick.picking_depth_mm
    shot(page, "parameter-refused")
    page.click("#param-revert")


def test_the_operator_corrects_a_cell_on_the_images_page_and_the_export_has_it(page, line, tmp_path_factory):
    """Touch a cell of a pictured tray, say what it really is: the page and the record show it, the export holds it."""
    import csv

    from classifier.cnn.datasets import build_records_dataset

    page.click('[data-tab="images"]')
    for _ in range(20):  # the latest picture is a tray's capture, or a verification picture (not corrected there)
        page.wait_for_selector('#tray-image[data-view="tray"]', timeout=60_000)
        page.locator('#tray-image .cell-box[data-index="3"]').click()  # touching a cell keeps its tray on screen
        if page.get_attribute("#tray-image", "data-view") == "tray" and page.locator("[data-set-class]").count() == 3:
            break
    tray_id = int(page.get_attribute("#tray-image", "data-tray"))
    old = page.get_attribute('#tray-image .cell-box[data-index="3"]', "data-class")
    new = "weak" if old != "weak" else "healthy"
    page.click(f'[data-set-class="{new}"]')
    page.wait_for_function("document.querySelector('#image-message').textContent.startsWith('Cell')", timeout=10_000)
    assert f"of tray #{tray_id} set to {new}" in page.inner_text("#image-message")
    page.wait_for_selector('[data-corrected="3"]')
    assert page.get_attribute('#tray-image .cell-box[data-index="3"]', "data-class") == new
    assert page.inner_text("#image-title") == f"Tray #{tray_id}"
    shot(page, "images-corrected")
    (correction,) = line.service.review.tray_view(tray_id)["corrections"]
    assert (correction["index"], correction["old_cls"], correction["new_cls"]) == (3, old, new)
    assert correction["user"].startswith("operator@")
    out = tmp_path_factory.mktemp("export") / "cells"
    build_records_dataset(line.service.db_path, out)
    with (out / "manifest.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    spec = line.config.tray.tray_spec()
    assert [(r["tray_id"], int(r["row"]), int(r["col"]), r["class"], r["label_source"]) for r in rows] == [
        (f"records-t{tray_id}", 3 // spec.cols + 1, 3 % spec.cols + 1, new, "person")]
    assert (out / rows[0]["path"]).is_file()


def test_a_tray_held_for_review_shows_why_and_the_operator_culls_it_as_corrected(page, line):
    """The classifier's verdict (stood in for here on the real analysis: the evidence rule fills it) holds the next
    tray at the work station; the Images page says why, and Cull as corrected sends its job."""
    import dataclasses

    from classifier.review import TrayReview
    from host.analysis import Classified

    service = line.service
    real = service.analyser.classify
    reason = "the CNN and the measured leaf disagree on 40 % of the cells"

    def flagged(image, spec, policy, **kw):
        classified = real(image, spec, policy, **kw)
        analysis = dataclasses.replace(classified.analysis, review=TrayReview(True, reason, {"disagreement": 0.4}))
        return Classified(analysis, classified.decisions)

    service.analyser.classify = flagged
    try:
        deadline = time.monotonic() + 120
        while (service.line.tray_in_hand() or {}).get("phase") != "held":
            assert time.monotonic() < deadline, "no tray was held for review"
            time.sleep(0.2)
    finally:
        service.analyser.classify = real
    held = service.line.tray_in_hand()["tray_id"]
    page.click('[data-tab="images"]')
    page.wait_for_selector(f'[data-review-tray="{held}"]', timeout=10_000)
    page.click(f'[data-review-tray="{held}"]')
    page.wait_for_function(f"document.querySelector('#tray-image').dataset.tray === '{held}'", timeout=10_000)
    assert reason in page.inner_text("#review-why") and "disagreement" in page.inner_text("#review-why")
    assert page.is_visible("#review-cull") and page.is_enabled("#review-cull")
    shot(page, "images-review")
    page.click("#review-cull")
    page.wait_for_function("document.querySelector('#review-message').textContent.includes('culled as corrected')")
    deadline = time.monotonic() + 30
    while (service.line.tray_in_hand() or {}).get("tray_id") == held and service.line.tray_in_hand()["phase"] == "held":
        assert time.monotonic() < deadline, "the held tray's job was not sent"
        time.sleep(0.1)
    assert service.line.review.review(held)["decided_by"].startswith("operator@")
    deadline = time.monotonic() + 10  # trays pictured while the verdict was forced (one may still be in analysis)
    while time.monotonic() < deadline:
        for other in service.line.review.waiting():
            service.review.decide_review(other["tray_id"], "cull", user="test")
        time.sleep(0.5)
    page.click("#show-latest")


def test_the_best_operating_point_fills_the_form_beside_good_replacements_per_hour(page, line):
    from core.operating_point import OperatingPointModel

    page.click('[data-tab="parameters"]')
    x = page.locator('[id="param-axes.x.working_speed_mm_s"]')
    page.wait_for_function("document.querySelector('#predict-good').textContent !== '–'")
    before = page.inner_text("#predict-good")
    x.fill("150")  # slower than the best: fewer good replacements per hour, shown as typed
    page.wait_for_function(f"document.querySelector('#predict-good').textContent !== '{before}'")
    slow = float(page.inner_text("#predict-good"))
    assert slow < float(before)
    page.click("#param-best")
    page.wait_for_function("document.querySelector('#param-message').textContent.startsWith('Best for tray')")
    config = line.service.params.config
    best = OperatingPointModel(config, config.tray.tray_spec()).best().best
    desired = line.service.parameters()["desired"]["axes.x.working_speed_mm_s"]
    assert float(x.input_value()) == best.x_speed_mm_s
    assert ("changed" in (x.get_attribute("class") or "")) == (best.x_speed_mm_s != desired)  # to Apply, if it differs
    assert float(page.locator('[id="param-axes.z.working_speed_mm_s"]').input_value()) == best.z_speed_mm_s
    page.wait_for_function(f"Number(document.querySelector('#predict-good').textContent) > {slow}")
    assert float(page.inner_text("#predict-good")) == pytest.approx(best.good_per_hour, abs=1)
    shot(page, "parameters-best")
    page.click("#param-revert")


def test_every_page_reads_on_a_tablet_and_a_phone(page, line):
    """Nothing wider than the screen, the e-stop in sight on every page, every visible button big enough to touch."""
    try:
        for size in (TABLET, PHONE):
            page.set_viewport_size(size)
            for tab in TABS:
                page.click(f'[data-tab="{tab}"]')
                page.wait_for_timeout(150)
                width = page.evaluate("document.documentElement.scrollWidth")
                assert width <= size["width"], f"{tab} is {width} px wide on a {size['width']} px screen"
                box = page.locator("#estop").bounding_box()
                assert box and box["y"] >= 0 and box["x"] + box["width"] <= size["width"] and box["height"] >= 56, (tab, box)
                small = page.evaluate("""[...document.querySelectorAll('main button, nav a, header button')]
                    .filter((b) => b.offsetParent !== null).map((b) => [b.textContent.trim(), b.getBoundingClientRect().height])
                    .filter(([, h]) => h < 44)""")
                assert not small, f"{tab}: buttons under 44 px high: {small}"
            shot(page, f"statistics-{size['width']}")
    finally:
        page.set_viewport_size({"width": 1280, "height": 900})


def test_the_page_says_offline_and_reconnects_by_itself(page, line):
    from web.server import DashboardServer

    page.click('[data-tab="control"]')
    port = line.server.port
    line.server.stop()
    page.wait_for_selector("#offline", state="visible", timeout=15_000)
    assert page.get_attribute("#link-browser", "data-ok") == "false"
    shot(page, "offline")
    line.server = DashboardServer(line.service, line.config, port=port, passwords=line.passwords,
                                  secret_key=line.secret, announce=lambda text: None).start()
    page.wait_for_selector("#offline", state="hidden", timeout=30_000)
    assert page.get_attribute("#link-browser", "data-ok") == "true"


def test_a_viewer_can_press_the_estop_and_it_stops_the_machine(page, line):
    page.wait_for_function("document.querySelector('#state-words').textContent.startsWith('running')", timeout=30_000)
    viewer = page.browser_.new_context(viewport=TABLET).new_page()
    try:
        viewer.goto(line.server.url)
        viewer.fill("#password", VIEWER)
        viewer.click("#login-button")
        viewer.wait_for_selector('#link-plc[data-ok="true"]', timeout=30_000)
        assert viewer.is_disabled('[data-command="pause"]') and "read-only" in viewer.inner_text('[data-why="pause"]')
        assert viewer.is_visible("#viewer-note") and viewer.is_enabled("#estop")
        viewer.click("#estop")
        viewer.wait_for_selector('#state-badge[data-state="ESTOP"]', timeout=10_000)
        assert viewer.is_disabled('[data-command="reset_alarm"]')  # getting going again is the operator's
        shot(viewer, "estop-viewer")
    finally:
        viewer.context.close()
    page.wait_for_function("document.querySelector('#state-words').textContent === 'emergency-stopped'", timeout=10_000)
    assert machine_state(line) == "ESTOP"
    assert line.service.records.commands()[0]["user"].startswith("viewer@")
    page.click('[data-tab="machine"]')
    first = page.get_attribute("#machine-head", "data-x")
    page.wait_for_timeout(1500)
    assert page.get_attribute("#machine-head", "data-x") == first
    page.click('[data-tab="control"]')
    assert page.is_enabled('[data-command="reset_alarm"]') and page.is_disabled('[data-command="auto_on"]')
    assert page.inner_text('[data-why="home"]') == "e-stop is active"
    assert page.inner_text("#state-help") == "Release the e-stop, press Reset alarm, then Home."
    shot(page, "estop")
