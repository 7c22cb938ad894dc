"""The dashboard through Flask's test client, against a real host on a real (emulated) PLC.

Every route's access level, CSRF and same-origin checks, login limits and expiry, the API's
validation messages, and that a refused request changes nothing on the machine or in the records.
"""

from __future__ import annotations

import io
import json
import re
import time
from pathlib import Path

import pytest
from web_rig import OPERATOR_PASSWORD, VIEWER_PASSWORD, LiveHost, passwords

from web.access import LEVELS, access_of
from web.app import create_app

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_VALUES = {"image_id": "20240101/tray-1"}


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    host = LiveHost(tmp_path_factory.mktemp("web"))
    yield host
    host.stop()


@pytest.fixture(scope="module")
def app(live):
    app = create_app(live.service, live.config, passwords=passwords())
    app.testing = True
    return app


def login(app, password: str):
    client = app.test_client()
    page = client.get("/login")
    token = re.search(r'name="csrf_token" value="([^"]+)"', page.get_data(as_text=True)).group(1)
    answer = client.post("/login", data={"password": password, "csrf_token": token})
    assert answer.status_code == 303, answer.get_data(as_text=True)
    client.csrf = client.get("/api/session").get_json()["csrf_token"]
    return client


@pytest.fixture(scope="module")
def operator(app):
    return login(app, OPERATOR_PASSWORD)


@pytest.fixture(scope="module")
def viewer(app):
    return login(app, VIEWER_PASSWORD)


def post(client, path, body=None, *, csrf=True, headers=None):
    sent = {"X-CSRF-Token": client.csrf} if csrf else {}
    sent.update(headers or {})
    return client.post(path, data=json.dumps(body if body is not None else {}), content_type="application/json",
                       headers=sent)


def routes(app):
    """(rule, method, url, level) for every route of the app."""
    out = []
    for rule in app.url_map.iter_rules():
        url = rule.rule
        for name in rule.arguments:
            url = url.replace(f"<path:{name}>", SAMPLE_VALUES.get(name, "x")).replace(f"<{name}>", SAMPLE_VALUES.get(name, "x"))
            url = url.replace(f"<int:{name}>", "1")
        for method in sorted(rule.methods - {"HEAD", "OPTIONS"}):
            out.append((rule, method, url, access_of(app, rule.endpoint)))
    return out


def call(client, method, url):
    if method == "GET":
        return client.get(url)
    return post(client, url, {})


def refusal_leaves_no_trace(live, before_commands: int, before_desired: dict):
    assert len(live.service.records.commands()) == before_commands
    assert live.service.parameters()["desired"] == before_desired


# --- the access policy, route by route ---------------------------------------------------------
def test_every_route_declares_an_access_level_and_only_posts_change_things(app):
    found = routes(app)
    assert len(found) > 20
    for rule, method, _url, level in found:
        assert level in LEVELS, f"{rule} has no access level"
        if level in ("operator", "stop"):
            assert method == "POST", f"{rule}: a route that changes something must be a POST, not {method}"
        if method == "GET":
            assert level in ("public", "viewer"), f"{rule}: a GET must change nothing, so it cannot need the operator"
    public = sorted({str(rule) for rule, _m, _u, level in found if level == "public"})
    assert public == ["/api/session", "/login", "/logout", "/static/<path:filename>"]
    # the one thing a viewer may change: stop the machine
    assert [(str(rule), method) for rule, method, _u, level in found if level == "stop"] == [("/api/estop", "POST")]
    assert {level for rule, method, _u, level in found if method == "POST" and level == "viewer"} == set()


def test_nobody_logged_in_reaches_nothing_but_the_login(app, live):
    client = app.test_client()
    client.csrf = client.get("/api/session").get_json()["csrf_token"]
    commands, desired = len(live.service.records.commands()), live.service.parameters()["desired"]
    for _rule, method, url, level in routes(app):
        if level == "public":
            continue
        answer = call(client, method, url)
        if url.startswith("/api/"):
            assert answer.status_code == 401, (method, url, answer.status_code)
            assert answer.get_json()["error"] == "log in first"
        else:
            assert answer.status_code == 302 and "/login" in answer.headers["Location"], (method, url)
    refusal_leaves_no_trace(live, commands, desired)


def test_a_viewer_reads_everything_and_changes_nothing(app, live, viewer):
    commands, desired = len(live.service.records.commands()), live.service.parameters()["desired"]
    state = live.runtime.status().state
    for rule, method, url, level in routes(app):
        if level in ("public", "stop"):
            continue  # the e-stop: tested on its own below
        if rule.endpoint == "api.events":
            continue  # a stream: tested below
        answer = call(viewer, method, url)
        if level == "viewer":
            assert answer.status_code not in (401, 403), (method, url, answer.status_code)
        else:
            assert answer.status_code == 403, (method, url, answer.status_code)
            assert "operator" in answer.get_json()["error"]
    refusal_leaves_no_trace(live, commands, desired)
    assert live.runtime.status().state == state


def test_every_login_may_press_the_estop_and_a_viewer_nothing_else(viewer, operator, live):
    commands = len(live.service.records.commands())
    assert post(viewer, "/api/estop", csrf=False).status_code == 403
    assert post(viewer, "/api/estop", headers={"Origin": "http://evil.example"}).status_code == 403
    through_command = post(viewer, "/api/command", {"command": "estop"})
    assert through_command.status_code == 403 and "POST /api/estop" in through_command.get_json()["error"]
    assert len(live.service.records.commands()) == commands and live.runtime.status().state.name == "BOOT"

    pressed = post(viewer, "/api/estop")
    assert pressed.status_code == 200 and pressed.get_json()["ok"] is True
    live.wait(lambda: live.runtime.status().state.name == "ESTOP", 10, "the viewer's e-stop")
    recorded = live.service.records.commands()[0]
    assert (recorded["name"], recorded["user"], recorded["ok"]) == ("estop", "viewer@127.0.0.1", 1)
    assert post(viewer, "/api/command", {"command": "reset_alarm"}).status_code == 403  # getting going again is the operator's
    assert live.runtime.status().state.name == "ESTOP"

    assert post(operator, "/api/estop").status_code == 200  # the operator's e-stop works the same way
    live.wait(lambda: (live.service.snapshot()["machine"] or {}).get("estop_coil"), 10, "the host sees the e-stop coil")
    reset = post(operator, "/api/command", {"command": "reset_alarm"})
    assert reset.status_code == 200, reset.get_json()
    live.wait(lambda: live.runtime.status().state.name == "BOOT", 10, "reset after the e-stop")
    assert [c["user"] for c in live.service.records.commands()[:3]] == ["operator@127.0.0.1"] * 2 + ["viewer@127.0.0.1"]


def test_state_changes_need_the_csrf_token_and_this_site_as_origin(operator, live):
    commands = len(live.service.records.commands())
    missing = post(operator, "/api/command", {"command": "home"}, csrf=False)
    assert missing.status_code == 403 and "CSRF" in missing.get_json()["error"]
    wrong = operator.post("/api/command", json={"command": "home"}, headers={"X-CSRF-Token": "forged"})
    assert wrong.status_code == 403
    foreign = post(operator, "/api/command", {"command": "home"}, headers={"Origin": "http://evil.example"})
    assert foreign.status_code == 403 and "another site" in foreign.get_json()["error"]
    assert len(live.service.records.commands()) == commands
    assert live.runtime.status().state.name == "BOOT"


def test_the_login_form_needs_its_csrf_token(app):
    client = app.test_client()
    client.get("/login")
    answer = client.post("/login", data={"password": OPERATOR_PASSWORD})
    assert answer.status_code == 403
    assert client.get("/api/session").get_json()["authenticated"] is False


# --- logins ----------------------------------------------------------------------------------
def test_wrong_passwords_are_rate_limited_even_for_the_right_one_afterwards(live):
    now = [1000.0]
    app = create_app(live.service, live.config, passwords=passwords())
    board = app.extensions["cullreplant"]
    board.limiter._clock = lambda: now[0]
    client = app.test_client()
    page = client.get("/login").get_data(as_text=True)
    token = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
    for _ in range(live.config.web.login_max_failures):
        assert client.post("/login", data={"password": "guess", "csrf_token": token}).status_code == 401
    locked = client.post("/login", data={"password": OPERATOR_PASSWORD, "csrf_token": token})
    assert locked.status_code == 429 and int(locked.headers["Retry-After"]) > 0
    assert "Too many wrong passwords" in locked.get_data(as_text=True)
    assert client.get("/api/session").get_json()["authenticated"] is False
    now[0] += live.config.web.login_lockout_s + 1
    assert client.post("/login", data={"password": OPERATOR_PASSWORD, "csrf_token": token}).status_code == 303
    assert client.get("/api/session").get_json()["role"] == "operator"


def test_a_login_expires(app):
    client = login(app, OPERATOR_PASSWORD)
    assert client.get("/api/snapshot").status_code == 200
    with client.session_transaction() as session:
        session["expires_t_s"] = time.time() - 1
    answer = client.get("/api/snapshot")
    assert answer.status_code == 401 and "expired" in answer.get_json()["error"]
    page = client.get("/")
    assert page.status_code == 302 and "expired=1" in page.headers["Location"]


def test_without_an_operator_password_the_start_up_token_logs_in(live):
    app = create_app(live.service, live.config, passwords=passwords(token="abcd-efgh-jkmn-pqrs"))
    assert "token printed" in app.test_client().get("/login").get_data(as_text=True)
    assert login(app, "abcd-efgh-jkmn-pqrs").get("/api/session").get_json()["role"] == "operator"
    assert login(app, VIEWER_PASSWORD).get("/api/session").get_json()["role"] == "viewer"


def test_logout_ends_the_session(app):
    client = login(app, VIEWER_PASSWORD)
    answer = client.post("/logout", data={"csrf_token": client.csrf})
    assert answer.status_code == 303
    assert client.get("/api/snapshot").status_code == 401


# --- the API's answers -------------------------------------------------------------------------
def test_commands_reach_the_plc_and_refusals_say_why(operator, live):
    unknown = post(operator, "/api/command", {"command": "fly"})
    assert unknown.status_code == 400 and "unknown command 'fly'" in unknown.get_json()["message"]
    no_name = post(operator, "/api/command", {"axis": "x"})
    assert no_name.status_code == 400 and '"command"' in no_name.get_json()["error"]
    not_json = operator.post("/api/command", data="home", headers={"X-CSRF-Token": operator.csrf})
    assert not_json.status_code == 400 and "JSON object" in not_json.get_json()["error"]
    refused = post(operator, "/api/command", {"command": "auto_on"})
    assert refused.status_code == 409
    assert refused.get_json() == {"ok": False, "result": "REFUSED_NOT_HOMED", "message": "home the machine first"}
    jog = post(operator, "/api/command", {"command": "jog", "axis": "w", "distance_mm": 5})
    assert jog.status_code == 409 and "axis must be x, y or z" in jog.get_json()["message"]
    home = post(operator, "/api/command", {"command": "home"})
    assert home.status_code == 200 and home.get_json()["ok"] is True
    live.wait(lambda: live.runtime.status().state.name in ("HOMING", "IDLE"), 10, "homing")
    recorded = live.service.records.commands()[0]
    assert recorded["name"] == "home" and recorded["user"] == "operator@127.0.0.1"


def test_parameters_are_checked_by_the_configurations_rules(operator, live):
    before = live.service.parameters()["desired"]
    bad = post(operator, "/api/parameters", {"changes": {"pick.picking_depth_mm": 500}})
    assert bad.status_code == 400
    assert bad.get_json()["error"] == "pick.picking_depth_mm = 500 is out of range: allowed 5 .. 100 mm"
    words = post(operator, "/api/parameters", {"changes": {"axes.x.working_speed_mm_s": "fast", "tray.spec": "72"}})
    assert words.status_code == 400 and "must be a number" in words.get_json()["error"]
    unknown = post(operator, "/api/parameters", {"changes": {"axes.x.stroke_mm": 10}})
    assert unknown.status_code == 400 and "unknown parameter 'axes.x.stroke_mm'" in unknown.get_json()["error"]
    empty = post(operator, "/api/parameters", {"changes": {}})
    assert empty.status_code == 400 and "changes" in empty.get_json()["error"]
    assert live.service.parameters()["desired"] == before  # all or nothing: tray.spec above was not taken either
    good = post(operator, "/api/parameters", {"changes": {"cull.confidence_min": 0.7}})
    assert good.status_code == 200
    assert good.get_json()["changed"] == {"cull.confidence_min": {"old": 0.6, "new": 0.7}}
    assert live.service.parameters()["desired"]["cull.confidence_min"] == 0.7
    change = live.service.records.parameter_changes()[-1]
    assert (change["name"], change["user"]) == ("cull.confidence_min", "operator@127.0.0.1")


def test_predicted_pick_success_follows_the_speeds(viewer):
    query = "x_speed_mm_s=230&z_speed_mm_s=130&depth_mm=40&moisture_pct=61"
    best = viewer.get(f"/api/predict?{query}").get_json()
    faster = viewer.get(f"/api/predict?{query.replace('x_speed_mm_s=230', 'x_speed_mm_s=330')}").get_json()
    assert best["success_pct"] > faster["success_pct"]
    missing = viewer.get("/api/predict?x_speed_mm_s=230")
    assert missing.status_code == 400 and "z_speed_mm_s" in missing.get_json()["error"]
    nan = viewer.get(f"/api/predict?{query.replace('depth_mm=40', 'depth_mm=nan')}")
    assert nan.status_code == 400 and "finite" in nan.get_json()["error"]


def test_good_replacements_per_hour_beside_the_prediction_and_the_best_operating_point(viewer):
    query = "x_speed_mm_s=230&z_speed_mm_s=130&depth_mm=40&moisture_pct=61&tray=50"
    paper = viewer.get(f"/api/predict?{query}").get_json()
    assert paper["tray"] == "50" and paper["good_per_hour"] > 0 and paper["verified_q_pct"] >= paper["first_pass_q_pct"]
    plan = viewer.get("/api/operating-point?tray=50&moisture_pct=61").get_json()["plan"]
    best = plan["best"]
    assert best["good_per_hour"] > plan["paper"]["good_per_hour"] and best["first_pass_q_pct"] >= plan["q_floor_pct"]
    again = viewer.get(f"/api/predict?x_speed_mm_s={best['x_speed_mm_s']}&z_speed_mm_s={best['z_speed_mm_s']}"
                       f"&depth_mm={best['depth_mm']}&moisture_pct=61&tray=50").get_json()
    assert again["good_per_hour"] == pytest.approx(best["good_per_hour"], rel=1e-3)
    assert viewer.get("/api/operating-point?tray=51").status_code == 400


def test_bad_inputs_get_clear_messages(operator, viewer):
    cases = [
        (viewer.get("/api/images/../../etc/passwd"), 404, "no image"),
        (viewer.get("/api/images/20240101/no-such-tray"), 404, "no image"),
        (viewer.get("/api/statistics?start_t_s=yesterday"), 400, "start_t_s must be a number"),
        (viewer.get("/api/statistics?start_t_s=10&end_t_s=5"), 400, "end_t_s must be later"),
        (viewer.get("/api/nothing-here"), 404, "no such API endpoint"),
        (viewer.post("/api/snapshot", headers={"X-CSRF-Token": viewer.csrf}), 405, "not allowed"),
        (post(operator, "/api/survival", {"tray_id": 1, "alive": "many"}), 400, "alive must be a whole number"),
        (post(operator, "/api/survival", {"tray_id": 99999, "alive": 3}), 400, "99999"),
        (post(operator, "/api/alarms/acknowledge", {"alarm_id": 99999}), 400, "no alarm 99999"),
        (post(operator, "/api/picture_test", {"zoom": 2}), 400, "tray_spec and roi"),
        (operator.post("/api/classify", headers={"X-CSRF-Token": operator.csrf}), 400, "choose a picture"),
        (operator.post("/api/classify", headers={"X-CSRF-Token": operator.csrf},
                       data={"image": (io.BytesIO(b"not a picture"), "tray.jpg")}), 400, "image"),
    ]
    for answer, status, words in cases:
        assert answer.status_code == status, (answer.request.path, answer.status_code, answer.get_data(as_text=True))
        body = answer.get_json()
        assert body["ok"] is False and words in body["error"], body


def test_the_algorithm_test_classifies_an_uploaded_photo(operator, live):
    import cv2
    import numpy as np

    from core.tray import parse_tray_spec
    from scene import SceneParams, random_truth, render_tray

    spec = parse_tray_spec("21")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(3)), SceneParams(tray_px=900.0), seed=3)
    photo = cv2.imencode(".jpg", scene.image)[1].tobytes()
    answer = operator.post("/api/classify", headers={"X-CSRF-Token": operator.csrf},
                           data={"image": (io.BytesIO(photo), "tray.jpg"), "tray_spec": "21"})
    assert answer.status_code == 200, answer.get_json()
    analysis = answer.get_json()["analysis"]
    assert (analysis["tray"]["rows"], analysis["tray"]["cols"]) == (3, 7) and len(analysis["cells"]) == 21
    truth = [t.cls for t in scene.truth]
    assert sum(c["class"] == t for c, t in zip(analysis["cells"], truth, strict=True)) >= 15
    image = operator.get(f"/api/images/{analysis['image_id']}")
    assert image.status_code == 200 and image.mimetype == "image/jpeg" and image.data[:2] == b"\xff\xd8"
    assert live.service.records.tray_rows() == []  # a test picture is not a tray


# --- live stream -------------------------------------------------------------------------------
def read_events(response, count: int, timeout_s: float = 10.0):
    """The first `count` SSE events as (event, data) pairs."""
    events, buffer = [], ""
    deadline = time.monotonic() + timeout_s
    for chunk in response.response:
        buffer += chunk.decode()
        while "\n\n" in buffer:
            block, buffer = buffer.split("\n\n", 1)
            fields = dict(line.split(": ", 1) for line in block.splitlines() if ": " in line)
            if "event" in fields:
                events.append((fields["event"], json.loads(fields["data"])))
        if len(events) >= count or time.monotonic() > deadline:
            break
    return events


def test_the_stream_sends_a_snapshot_then_only_what_changed(operator, live):
    response = operator.get("/api/events", buffered=False)
    assert response.mimetype == "text/event-stream"
    try:
        (kind, first), = read_events(response, 1)
        assert kind == "snapshot"
        assert {"machine", "links", "parameters", "alarms", "totals", "controls", "state_text"} <= set(first)
        assert first["controls"]["estop"]["enabled"] is True
        live.service.set_parameters({"pick.safe_height_mm": 20.0}, user="test")
        for kind, data in read_events(response, 30):
            # a delta of the parameters taken just before the change (the PLC's applied values moving) may come first
            if kind == "delta" and data.get("parameters", {}).get("desired", {}).get("pick.safe_height_mm") == 20.0:
                assert data["version"] > first["version"]
                assert "links" not in data or data["links"] != first["links"]
                break
        else:
            raise AssertionError("no delta with the changed parameter")
    finally:
        response.close()


def test_the_stream_ends_when_the_login_expires(app):
    client = login(app, VIEWER_PASSWORD)
    with client.session_transaction() as session:
        session["expires_t_s"] = time.time() + 0.3
    response = client.get("/api/events", buffered=False)
    try:
        kinds = [kind for kind, _ in read_events(response, 50, timeout_s=10)]
    finally:
        response.close()
    assert kinds[0] == "snapshot" and kinds[-1] == "expired"


# --- pages and assets ----------------------------------------------------------------------------
def test_pages_and_assets_come_from_the_app_itself(app, viewer):
    page = viewer.get("/")
    html = page.get_data(as_text=True)
    assert page.status_code == 200 and "E-STOP" in html
    assert "default-src 'self'" in page.headers["Content-Security-Policy"]
    assert page.headers["X-Frame-Options"] == "DENY"
    anonymous = app.test_client()
    for path in sorted((ROOT / "web" / "static").rglob("*")):
        if path.is_file():
            asset = anonymous.get(f"/static/{path.relative_to(ROOT / 'web' / 'static').as_posix()}")
            assert asset.status_code == 200, path
            text = path.read_text(encoding="utf-8")
            # nothing fetched from elsewhere (the SVG namespace URI is a name, not a download)
            fetched = re.findall(r"""(?:src=|href=|from\s*|import\(\s*)["'](?:https?:)?//|url\(\s*["']?(?:https?:)?//""", text)
            assert not fetched, f"{path} loads something from another site"
    for template in (ROOT / "web" / "templates").glob("*.html"):
        assert not re.search(r"""(src|href)=["']https?://""", template.read_text()), template


def test_csv_export_is_a_download(viewer):
    answer = viewer.get("/api/statistics.csv")
    assert answer.status_code == 200 and answer.mimetype == "text/csv"
    assert answer.headers["Content-Disposition"].startswith("attachment;")
    assert answer.get_data(as_text=True).splitlines()[0].startswith("tray_id,spec,cells")


def test_docs_api_md_documents_every_api_route(app):
    documented = set(re.findall(r"^### (GET|POST) (/api/\S+)", (ROOT / "docs" / "api.md").read_text(), re.M))
    documented = {(m, p.replace("&lt;", "<").replace("&gt;", ">")) for m, p in documented}
    served = {(method, str(rule).replace("<path:", "<").replace("<int:", "<")) for rule, method, _url, _level in routes(app)
              if str(rule).startswith("/api/")}
    assert served == documented


def test_plugs_weighed_for_a_finished_tray_give_its_h(live, operator, viewer):
    """H (issue 14: always "-"): the machine cannot weigh; the operator enters the plug masses of a finished tray."""
    from core import metrics
    from host.records import TraySummary

    records = live.service.records
    trays = [records.new_tray(spec_name="2x5", rows=2, cols=5, capture_seq=None, captured_t_s=time.time(),
                              method="threshold", path_order="row-major") for _ in range(2)]
    done, still_open = trays
    records.close_tray(done, TraySummary(metrics.CullCounts(2, 0, 0), metrics.CullCounts(2, 0, 0), culled=2, replanted=2,
                                         flagged=0, rounds=1, cycle_s_mean=5.0, work_s=20.0, verify_s=2.0))
    body = {"tray_id": done, "mass_before_g": 50.0, "mass_after_g": 45.0}
    assert post(viewer, "/api/breakage", body).status_code == 403
    cases = [
        ({**body, "mass_before_g": "heavy"}, "mass_before_g must be a mass in g above 0"),
        ({**body, "mass_after_g": 0}, "mass_after_g must be a mass in g above 0"),
        ({**body, "mass_after_g": 51.0}, "more than mass_before_g"),
        ({**body, "tray_id": still_open}, f"tray {still_open} is open, not finished"),
        ({**body, "tray_id": 99999}, "no tray 99999"),
    ]
    for sent, words in cases:
        answer = post(operator, "/api/breakage", sent)
        assert answer.status_code == 400 and words in answer.get_json()["error"], answer.get_json()
    assert records.tray(done).breakage_pct is None  # a refused weighing changes nothing
    answer = post(operator, "/api/breakage", body)
    assert answer.status_code == 200 and answer.get_json()["tray"]["H_pct"] == 10.0
    totals = viewer.get("/api/statistics").get_json()["totals"]
    assert totals["H_pct"] is not None and totals["H_trays"] >= 1
    (entry,) = records.query("SELECT user, value FROM entries WHERE tray_id = ? AND what = 'breakage_g'", (done,))
    assert entry["user"].startswith("operator@") and json.loads(entry["value"]) == [50.0, 45.0]
