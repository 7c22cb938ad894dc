"""The /lab routes (a Flask blueprint): for people and tests on the bench, never for the host's control logic.

The world's truth per tray, scores, fault injection, scenario loading, the supply tray, the
emulator's speed factor. Given a fault board (the emulator hands in
plc_emulator.bench_faults.BenchFaults), /lab/faults and scenario files reach the PLC's faults too.
"""

from __future__ import annotations

from flask import Blueprint, jsonify, request

from conveyor.lab_context import json_body, lab
from conveyor.scenario import fault_catalogue, load_scenario
from core.errors import UserError

lab_routes = Blueprint("lab", __name__, url_prefix="/lab")
INDEX = {"/lab/state": "GET", "/lab/trays": "GET", "/lab/trays/<id>": "GET truth",
         "/lab/trays/<id>/remove": "POST: lift a tray off the belt", "/lab/score": "GET, or POST {predictions}",
         "/lab/faults": "GET, POST {name: value}", "/lab/scenario": "POST TOML text, or JSON {path}",
         "/lab/supply/replace": "POST", "/lab/speed": "GET, POST {speed_factor}"}


@lab_routes.get("/state")
def state():
    return jsonify(lab().world.state())


@lab_routes.get("/trays")
def trays():
    return jsonify(lab().world.tray_summaries())


@lab_routes.get("/trays/<int:tray_id>")
def tray(tray_id: int):
    return jsonify(lab().world.truth(tray_id))


@lab_routes.post("/trays/<int:tray_id>/remove")
def remove(tray_id: int):
    lab().world.remove_tray(tray_id)
    return jsonify(ok=True)


@lab_routes.route("/score", methods=["GET", "POST"])
def score():
    predictions = _predictions(json_body()) if request.method == "POST" else None
    try:
        return jsonify(lab().world.score_summary(predictions))
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _predictions(body: dict) -> dict[int, list]:
    raw = body.get("predictions", {})
    if not isinstance(raw, dict):
        raise UserError("predictions must be an object {tray_id: [class per cell]}")
    try:
        return {int(k): list(v) for k, v in raw.items()}
    except (TypeError, ValueError):
        raise UserError("predictions must map tray ids to lists of classes") from None


@lab_routes.route("/faults", methods=["GET", "POST"])
def faults():
    server = lab()
    board, world = server.fault_board, server.world
    if request.method == "POST":
        if board is not None:
            board.set_many(json_body())
        else:
            for name, value in json_body().items():
                world.set_fault(name, value)
    if board is not None:
        return jsonify(board.describe())
    body = world.faults()
    return jsonify({**body, "catalogue": fault_catalogue(body)})


@lab_routes.post("/scenario")
def scenario():
    server = lab()
    board, world = server.fault_board, server.world
    extra = board.extra_checkers() if board is not None else None
    if request.is_json:
        path = json_body().get("path")
        if not isinstance(path, str):
            raise UserError("give the scenario as TOML text, or JSON {\"path\": FILE}")
        loaded = load_scenario(path, bench=world.config.conveyor.bench, extra_faults=extra)
    else:
        loaded = load_scenario("posted scenario", text=request.get_data(as_text=True), bench=world.config.conveyor.bench,
                               extra_faults=extra)
    world.load_scenario(loaded)
    if board is not None:
        board.schedule(loaded.extra_faults)
    if loaded.speed_factor is not None and server.speed is not None:
        server.speed.set_speed_factor(loaded.speed_factor)
    return jsonify(loaded=loaded.name, trays=len(loaded.trays), faults=len(loaded.faults) + len(loaded.extra_faults))


@lab_routes.post("/supply/replace")
def supply():
    return jsonify(lab().world.replace_supply())


@lab_routes.route("/speed", methods=["GET", "POST"])
def speed():
    control = lab().speed
    if control is None:
        raise UserError("this server was started without a speed control (no PLC runtime attached)")
    if request.method == "POST":
        factor = json_body().get("speed_factor")
        if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not 0 <= factor <= 1000:
            raise UserError(f"speed_factor must be a number 0 .. 1000 (0 = as fast as possible), got {factor!r}")
        control.set_speed_factor(float(factor))
    return jsonify(speed_factor=control.speed_factor)
