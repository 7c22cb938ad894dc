"""Good replacements per hour: the paper's machine (examples/paper-2023.toml) against the product defaults,
per tray spec, and each change alone (blended motion, nearest supply, the planned speeds, the optimized order,
the PLC's own retries within a job).

Each profile works the same seeded trays of the real bench world (conveyor.world.BenchWorld: its trays,
supply table, jaw and pick physics) under the product's PlcRuntime at speed factor 0. The bench plays
the host with a perfect re-image: after each job it reads the world's truth and, for
`cull.verify_rounds` rounds, sends the failed cells again (a plug still in place or a fallen seedling:
cull and replant; an emptied cavity: replant only), in the order host.path.plan_job gives; an empty job
releases the tray. The classifier is out of the loop (it is the same in both profiles), so this
measures motion, order and operating point alone.

work_s = the cells' cycle times (PLC seconds, waits for the supply swap excluded) + one re-image of
`core.operating_point.DEFAULT_REIMAGE_S` after each job; good = bad cells healthy after the last round.
`cullreplant demo --json` counts its work_s the same way (PLC clock, modelled re-image).
Beside each measurement: core.operating_point's prediction for the same profile. The paper against the defaults
is also run over SPREAD_SEEDS (10 trays of 50 holes each): one seed's gain is as much luck as design.
"""

from __future__ import annotations

from core.config import PAPER_PROFILE_TOML, MachineConfig, load_config
from core.contract.vocabulary import Command, State
from core.operating_point import DEFAULT_REIMAGE_S, OperatingPointModel

PAPER_TOML = PAPER_PROFILE_TOML
SPECS = ("21", "32", "50", "72", "200")
SHARE_SPEC = "50"
SEED = 11
# One seed's ~75 bad cells leave the gain to luck (first-pass Q moves by several points from seed to seed), so the
# 50-hole pair is also run over this many seeds of 10 trays each, the command `cullreplant demo --json` compares.
SPREAD_SEEDS = tuple(range(101, 117))


def _config(base: MachineConfig | None, holes: str, overrides: dict) -> MachineConfig:
    path = PAPER_TOML if base is None else None
    over = {"plc": {"speed_factor": 0.0, "hold_tray_after_job": True}, "tray": {"spec": holes}}
    for key, value in overrides.items():
        over.setdefault(key, {}).update(value)
    config = load_config(path, overrides=over)
    spec = config.tray.tray_spec(holes)
    if config.pick.picking_depth_mm > spec.depth_mm - 5:  # 200 holes: 35 mm cells, shallower than eq. 1's range
        over.setdefault("pick", {})["picking_depth_mm"] = spec.depth_mm - 5
        config = load_config(path, overrides=over)
    return config


def profiles(holes: str) -> dict[str, MachineConfig]:
    """The paper, the defaults, and the paper with one change each (the speeds: plan-speeds' best for the tray)."""
    paper = _config(None, holes, {})
    defaults = _config(load_config(), holes, {})
    best = OperatingPointModel(defaults, defaults.tray.tray_spec(holes)).best().best
    speeds = {"axes": {"x": {"working_speed_mm_s": best.x_speed_mm_s}, "y": {"working_speed_mm_s": best.x_speed_mm_s},
                       "z": {"working_speed_mm_s": best.z_speed_mm_s}}, "pick": {"picking_depth_mm": best.depth_mm}}
    out = {"paper": paper, "defaults": defaults}
    if holes == SHARE_SPEC:
        out.update({
            "paper+blended": _config(None, holes, {"plc": {"motion": "blended"}}),
            "paper+nearest": _config(None, holes, {"cull": {"supply_order": "nearest"}}),
            "paper+speeds": _config(None, holes, speeds),
            "paper+optimized": _config(None, holes, {"cull": {"path_order": "optimized"}}),
            "paper+plc_retries": _config(None, holes, {"pick": {"cull_retries": defaults.pick.cull_retries,
                                                                "replant_retries": defaults.pick.replant_retries}}),
        })
    return out


def work_trays(config: MachineConfig, trays: int, seed: int = SEED) -> dict:
    from conveyor.world import BenchWorld
    from host.path import plan_job
    from plc_emulator.runtime import PlcRuntime

    world = BenchWorld(config, None, seed=seed)
    rt = PlcRuntime(config, world, seed=seed)
    seq = iter(range(1, 1_000_000))

    def command(c: Command) -> None:
        rt.command(next(seq), c)

    def until(predicate, timeout_s=3000.0) -> None:
        if not rt.run_until(predicate, timeout_s):
            raise RuntimeError(f"bench_speed: stuck in {rt.state.name} ({rt.status().alarm_name})")

    command(Command.HOME)
    until(lambda r: r.state == State.IDLE)
    command(Command.AUTO_ON)
    classes = config.cull.classes
    good = bad_total = jobs = first_ok = cycles = 0
    cycle_s = 0.0
    step_s: dict[str, float] = {}
    job_id = 0
    for _ in range(trays):
        until(lambda r: r.state == State.AUTO_WAIT_JOB)
        tray_id = world.capture(rt.status().station_capture_seq).tray_id
        bad = [i for i, c in enumerate(world.truth(tray_id)["cells"]) if c["intake"] in classes]
        bad_total += len(bad)
        cull, replant_only = list(bad), []
        for round_no in range(config.cull.verify_rounds + 1):
            if not cull and not replant_only:
                break
            cells = sorted(cull + replant_only)
            status = rt.status()
            order = plan_job(config, config.tray.tray_spec(), cells, config.cull.path_order,
                             supply_remaining=status.supply_remaining, head_xy=(status.x_mm, status.y_mm))
            job_id += 1
            rt.stage_job(job_id=job_id, tray_rows=config.tray.tray_spec().rows, tray_cols=config.tray.tray_spec().cols,
                         cull_mask=frozenset(cells), replant_mask=frozenset(replant_only), cull_order=tuple(order))
            command(Command.START_JOB)
            while True:
                until(lambda r: r.sequencer is None or r.state == State.ALARM)
                if rt.state != State.ALARM:
                    break
                if rt.status().alarm_name != "SUPPLY_EXHAUSTED":
                    raise RuntimeError(f"bench_speed: alarm {rt.status().alarm_name}")
                world.replace_supply()
                command(Command.SUPPLY_REPLACED)
            jobs += 1
            _add_step_times(step_s, rt.last_job.timings)
            cycle_s += sum(rt.last_job.cycle_s.values())
            cycles += len(rt.last_job.cycle_s)
            now = world.truth(tray_id)["cells"]
            if round_no == 0:
                first_ok = first_ok + sum(1 for i in bad if now[i]["now"] == "healthy")
            failed = [i for i in bad if now[i]["now"] != "healthy"]
            replant_only = [i for i in failed if now[i]["now"] == "no plug"]  # an emptied cavity
            cull = [i for i in failed if i not in replant_only]  # a plug still in place, a fallen seedling
        good += sum(1 for i in bad if world.truth(tray_id)["cells"][i]["now"] == "healthy")
        job_id += 1
        rt.stage_job(job_id=job_id, cull_mask=frozenset())
        command(Command.START_JOB)  # the empty job releases the tray
        until(lambda r: r.state != State.AUTO_WAIT_JOB or r.sequencer is None, 60)
    images = jobs if config.cull.verify_rounds > 0 else 0
    work_s = cycle_s + images * DEFAULT_REIMAGE_S
    return {"trays": trays, "bad_cells": bad_total, "good": good, "jobs": jobs, "cycle_s": round(cycle_s, 2),
            "work_s": round(work_s, 2), "good_per_hour": round(3600 * good / work_s, 1) if work_s else None,
            "first_pass_q_pct": round(100 * first_ok / bad_total, 2) if bad_total else None,
            "verified_q_pct": round(100 * good / bad_total, 2) if bad_total else None,
            "cycles": cycles, "cycle_s_mean": round(cycle_s / max(1, cycles), 3),
            "step_s_per_cell": {step: round(t / max(1, cycles), 3) for step, t in step_s.items()}}


def _add_step_times(totals: dict[str, float], timings) -> None:
    """A job's (cell, step, start s, duration s) in PLC seconds: a step lasts until the next one starts, so time that
    blended steps share counts once, and the steps of a job add up to its cycle seconds."""
    ordered = sorted(timings, key=lambda t: t[2])
    for (_, step, start_s, duration_s), after in zip(ordered, [*ordered[1:], None], strict=True):
        end_s = start_s + duration_s if after is None else after[2]
        totals[step] = totals.get(step, 0.0) + max(0.0, end_s - start_s)


def predicted(config: MachineConfig, holes: str) -> dict:
    model = OperatingPointModel(config, config.tray.tray_spec(holes))
    a = config.axes
    e = model.evaluate(a.x.working_speed_mm_s, a.z.working_speed_mm_s, config.pick.picking_depth_mm)
    return {"cycle_s": round(e.cycle_s, 3), "first_pass_q_pct": round(e.first_pass_q_pct, 2),
            "verified_q_pct": round(e.verified_q_pct, 2), "good_per_hour": round(e.good_per_hour, 1)}


def run(quick: bool) -> dict:
    out: dict = {}
    for holes in (SHARE_SPEC,) if quick else SPECS:
        trays = 2 if quick else (20 if holes == SHARE_SPEC else 10)
        rows = {}
        for name, config in profiles(holes).items():
            rows[name] = {"measured": work_trays(config, trays), "predicted": predicted(config, holes)}
        paper = rows["paper"]["measured"]["good_per_hour"]
        for row in rows.values():
            row["gain"] = round(row["measured"]["good_per_hour"] / paper, 3) if paper else None
        out[f"{holes}_holes"] = rows
    if not quick:
        out["50_holes_over_seeds"] = over_seeds(SPREAD_SEEDS)
    return out


def over_seeds(seeds, names: tuple[str, ...] = ("defaults",)) -> dict:
    """The paper's machine against each profile of `names` (the defaults; or each change alone, `profiles`), 10 trays
    of 50 holes per seed, the same seeds for every profile: the gain per seed and its spread."""
    import statistics

    chosen = {name: config for name, config in profiles(SHARE_SPEC).items() if name in ("paper", *names)}
    per_seed = {}
    for seed in seeds:
        good = {name: work_trays(config, 10, seed)["good_per_hour"] for name, config in chosen.items()}
        per_seed[seed] = {**good, **{f"gain_{name}" if len(names) > 1 else "gain": round(good[name] / good["paper"], 3)
                                     for name in names}}
    out: dict = {"trays_per_seed": 10, "per_seed": per_seed}
    for name in names:
        key = f"gain_{name}" if len(names) > 1 else "gain"
        gains = [row[key] for row in per_seed.values()]
        prefix = f"{name}_" if len(names) > 1 else ""
        out.update({f"{prefix}gain_mean": round(statistics.fmean(gains), 3), f"{prefix}gain_sd": round(statistics.stdev(gains), 3),
                    f"{prefix}gain_se": round(statistics.stdev(gains) / len(gains) ** 0.5, 3),
                    f"{prefix}gain_min": min(gains), f"{prefix}gain_max": max(gains),
                    f"{prefix}seeds_at_1.3x_or_more": sum(g >= 1.3 for g in gains)})
    out["good_per_hour_mean"] = {name: round(statistics.fmean(r[name] for r in per_seed.values()), 1) for name in chosen}
    return out


def shares_over_seeds(seeds=SPREAD_SEEDS) -> dict:
    """Each change alone over the seeds (`python -m bench.bench_speed --shares`, about 15 min): one seed's share of a
    few per cent is within its sampling spread."""
    return over_seeds(seeds, tuple(name for name in profiles(SHARE_SPEC) if name.startswith("paper+")) + ("defaults",))


if __name__ == "__main__":
    import json
    import sys

    args = sys.argv[1:]
    if "--seeds" in args:  # e.g. --seeds 101-132: the paper's machine against the defaults over those seeds alone
        first, _, last = args[args.index("--seeds") + 1].partition("-")
        seeds = range(int(first), int(last or first) + 1)
        if len(seeds) < 2:
            sys.exit(f"--seeds {first}-{last}: give two or more seeds, FIRST-LAST (the spread needs them)")
        print(json.dumps(over_seeds(seeds), indent=1))
    else:
        print(json.dumps(shares_over_seeds() if "--shares" in args else run("--quick" in args), indent=1))
