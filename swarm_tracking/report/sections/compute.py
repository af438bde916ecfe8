"""The compute section: real-time factor, per-tick latency, CPU and memory (docs/architecture.md §7)."""

from __future__ import annotations

import numpy as np

from swarm_tracking.report import metrics as m
from swarm_tracking.report import rundir
from swarm_tracking.report.load import Run
from swarm_tracking.report.sections.common import number, wall_clock


def compute_metrics(run: Run, skipped: list[str]) -> dict:
    out: dict = {}
    world = [tab.get("world_sim", {}) for _, tab in run.diagnostics]
    rtf = [float(w["real_time_factor"]) for w in world if "real_time_factor" in w]
    if rtf:
        out["real_time_factor"] = rtf[-1]
        out["real_time_factor_source"] = "/diagnostics (world_sim, last report)"
    clock_is_wall = run.clock is not None and len(run.clock) >= 2 and not np.array_equal(run.clock.stamp, run.clock.log)
    rec = run.recorder_metadata or {}
    if not rtf and clock_is_wall:
        out["real_time_factor"] = m.real_time_factor(run.clock.stamp, run.clock.log)
        out["real_time_factor_source"] = "/clock sim time against the bag's log time (wall)"
    elif not rtf and number(rec.get("wall_seconds")) and run.clock is not None and len(run.clock) >= 2:
        out["real_time_factor"] = float((run.clock.stamp[-1] - run.clock.stamp[0]) * 1e-9 / number(rec["wall_seconds"]))
        out["real_time_factor_source"] = (
            "recorded sim time over the recorder's wall seconds (includes its start-up wait)"
        )
    elif not rtf:
        skipped.append("real-time factor: no /diagnostics, and the bag has no wall clock")
    if clock_is_wall:
        out["wall_time"] = float((run.clock.log[-1] - run.clock.log[0]) * 1e-9)
    # per-tick latency: a robot's sensor input of tick k (wheels/state stamped t_k, published by
    # world_sim with the tick's sensors) to its wheels/command stamped t_k, both by the bag's
    # log time (the recorder's receive clock)
    lat_all, per_robot = [], {}
    for i in sorted(run.robot):
        topics = run.robot[i]
        state, command = topics.get("wheels/state"), topics.get("wheels/command")
        if state is None or command is None or not len(state) or not len(command):
            continue
        if wall_clock(state.pub) and wall_clock(command.pub):
            lat = m.latencies(state.stamp, state.pub, command.stamp, command.pub)  # publish time = wall receive time
            latency_clock = "the bag's publish time (wall clock at receipt)"
        elif np.array_equal(state.log, state.stamp) and np.array_equal(command.log, command.stamp):
            continue  # log time = the header stamp (swarm_record's choice): no receive clock to measure with
        else:
            lat = m.latencies(state.stamp, state.log, command.stamp, command.log)
            latency_clock = "the bag's log time (receive clock)"
        if len(lat):
            lat_all.append(lat)
            per_robot[f"robot_{i}"] = m.window_stats(lat)
    if lat_all:
        out["latency_sensor_to_command_s"] = m.window_stats(np.concatenate(lat_all))
        out["latency_per_robot_s"] = per_robot
        out["latency_clock"] = latency_clock
    else:
        skipped.append(
            "latency sensor -> wheels/command: the bag holds simulated time only (log time = header stamp, publish "
            "time = sim time at receipt); needs a receive clock (e.g. wall-clock publish time) to measure"
        )
    if number(rec.get("cpu_per_tick_ms")) is not None:
        out["recorder_cpu_per_tick_ms"] = number(rec["cpu_per_tick_ms"])
    if run.diagnostics:
        last = run.diagnostics[-1][1]
        robots = {}
        for name, kv in last.items():
            if name.startswith("world_sim: "):
                robots[name.split(": ", 1)[1]] = {k: (int(v) if v.lstrip("-").isdigit() else v) for k, v in kv.items()}
        out["world_diagnostics"] = {"stamp": run.diagnostics[-1][0] * 1e-9, "robots": robots}
    out.update(beside_the_bag(run, skipped))
    return out


def beside_the_bag(run: Run, skipped: list[str]) -> dict:
    """What the launcher leaves beside the bag: world_sim's end-of-run ``summary.json`` (its own
    real-time factor over the whole run and its contact counters, a second opinion on the
    safety figures) and ``launch.json``.

    CPU and memory per robot (choice): a bag holds no process figures, and the pids in
    launch.json are gone after the run, so they are read only when the launcher recorded them
    per child in launch.json (``children[].cpu_seconds`` and ``children[].max_rss_mb``);
    otherwise the report says they are not available."""
    out: dict = {}
    summary = rundir.read_summary(run.path)
    if isinstance(summary, dict):
        robots = summary.get("robots") or []
        out["world_summary"] = {
            "real_time_factor": summary.get("real_time_factor"),
            "wall_time": summary.get("wall_time"),
            "sim_time": summary.get("sim_time"),
            "ticks": summary.get("ticks"),
            "min_clearance": summary.get("min_clearance"),
            "contacts": {r.get("name", str(k)): r.get("contacts") for k, r in enumerate(robots)},
            "late_ticks": {r.get("name", str(k)): r.get("late_ticks") for k, r in enumerate(robots)},
        }
    launch = rundir.read_launch(run.path)
    per_process = {}
    if isinstance(launch, dict):
        for child in launch.get("children") or []:
            if number(child.get("cpu_seconds")) is not None or number(child.get("max_rss_mb")) is not None:
                per_process[str(child.get("name"))] = {
                    "role": child.get("role"),
                    "cpu_seconds": number(child.get("cpu_seconds")),
                    "max_rss_mb": number(child.get("max_rss_mb")),
                }
        if number(launch.get("wall_time")) is not None:
            out["launch_wall_time"] = number(launch["wall_time"])
    if per_process:
        out["per_process"] = per_process
        robots = [v for v in per_process.values() if v["role"] == "robot"]
        ticks = len(run.truth_ns)
        cpu = [v["cpu_seconds"] for v in robots if v["cpu_seconds"] is not None]
        rss = [v["max_rss_mb"] for v in robots if v["max_rss_mb"] is not None]
        if cpu or rss:
            out["per_robot_process"] = {
                "processes": len(robots),
                "cpu_seconds_mean": float(np.mean(cpu)) if cpu else None,
                "cpu_ms_per_tick_mean": float(np.mean(cpu)) * 1e3 / ticks if cpu and ticks else None,
                "max_rss_mb_mean": float(np.mean(rss)) if rss else None,
                "max_rss_mb_max": float(np.max(rss)) if rss else None,
            }
    else:
        skipped.append(
            "CPU and memory per robot: not in the bag; launch.json has no per-child cpu_seconds / max_rss_mb"
        )
    return out
