"""The faults section: each injected fault on the time axis and the lattice error's recovery
time after it (issue 11 §1).

Where the faults come from (the first that has a ``faults`` list): world_sim's ``summary.json``
beside the bag (with the tick each was applied at, and ``dead_robots``: the simulated time each
killed robot died), else the run's ``scenario.yaml`` (what the launcher resolved, the
``--fault`` options included), else the scenario the report was given. A bag without either has
no faults: the section says so and is otherwise empty.

A fault: ``{kind, robots, start, end, value}`` (``robots``: names ``robot_i`` or indices; target
indices for ``target_speed``; ``end`` None for an instant fault).

Recovery (choice, documented in report.json ``faults.definition``): the working robots are the
robots in the world (an added robot from its first pose on) minus the killed ones from their
death on and the frozen ones while frozen. Their lattice error is eq. (1) on the lattice of the
working robots alone (a dead or frozen body is not a neighbour: the lattice the swarm is to
rebuild is the working robots'), and the recovery time is metrics.recovery_time of its per-tick
95th percentile over the working robots: seconds from the fault's start until the p95 is below
metrics.RECOVERY_THRESHOLD (0.10) and stays below it for metrics.RECOVERY_HOLD (2 s) past the
fault's end. The p95, not the mean, because 0.10 is the project's "lattice holds" bound on the
per-tick p95 (report["lattice"]["after"]["p95_max"], the launcher's end-to-end test), 0.05 its
bound on the mean (convergence); measured (bench/bench_faults.py, 12 robots, 3 killed at 20 s,
seed 1): the survivors' mean went from 0.023 only to 0.05-0.07, never above 0.10, while their p95
went from 0.09 to 0.21. Also given: the same on the per-tick mean (``recovery_mean_s``) and on the
lattice with every body as a neighbour (``recovery_with_bodies_s``: what the robots' sensors see,
a dead body still returns IR).
"""

from __future__ import annotations

import re

import numpy as np

from swarm_tracking.report import metrics as m
from swarm_tracking.report import rundir
from swarm_tracking.report.derived import Derived
from swarm_tracking.report.load import Run

#: fault kinds that take their robots out of the working swarm: kill from the robot's death on,
#: freeze while it lasts (it stands still, counted live by world_sim but commanding nothing)
OUT_OF_SWARM = ("kill", "freeze")
#: fault kinds whose ``robots`` are target indices
TARGET_FAULTS = ("target_speed",)

_ROBOT_NAME = re.compile(r"^/?robot_(\d+)$")


def robot_index(name) -> int | None:
    """``robot_3``, ``/robot_3``, 3 or ``"3"`` -> 3; None for anything else."""
    if isinstance(name, bool):
        return None
    if isinstance(name, int):
        return name if name >= 0 else None
    text = str(name).strip()
    if text.isdigit():
        return int(text)
    match = _ROBOT_NAME.match(text)
    return int(match.group(1)) if match else None


def read_faults(run: Run, scenario=None) -> tuple[list[dict], dict, str, list[str]]:
    """(faults, dead_robots, source, problems) of the run: the raw fault dicts, world_sim's
    ``dead_robots`` ({name: sim time}), where they came from, and one line per malformed entry
    (left out)."""
    summary = rundir.read_summary(run.path)
    summary = summary if isinstance(summary, dict) else {}
    dead = summary.get("dead_robots") if isinstance(summary.get("dead_robots"), dict) else {}
    raw, source = None, "none (no faults in summary.json or scenario.yaml)"
    if isinstance(summary.get("faults"), list):
        raw, source = summary["faults"], "summary.json (world_sim)"
    else:
        mapping = rundir.read_scenario_mapping(run.path)
        if mapping is not None and isinstance(mapping.get("faults"), list):
            raw, source = mapping["faults"], "scenario.yaml"
        elif scenario is not None and getattr(scenario, "faults", None):
            given = scenario.faults
            raw = [f.to_dict() if hasattr(f, "to_dict") else dict(f) for f in given]
            source = f"scenario {getattr(scenario, 'source', '')}".strip()
    faults, problems = [], []
    for k, entry in enumerate(raw or []):
        fault, problem = _normalise(entry)
        if problem:
            problems.append(f"fault {k} ({source}): {problem}; left out")
        else:
            faults.append(fault)
    faults.sort(key=lambda f: f["start"])
    return faults, {str(k): v for k, v in dead.items()}, source, problems


def _number(value, key: str, optional: bool):
    if value is None and optional:
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{key} is not a number: {value!r}") from None
    if not np.isfinite(x):
        raise ValueError(f"{key} is not finite: {value!r}")
    return x


def _normalise(entry) -> tuple[dict, str | None]:
    if not isinstance(entry, dict):
        return {}, f"not a mapping: {entry!r}"
    try:
        kind = str(entry["kind"])
        start = _number(entry.get("start"), "start", optional=False)
        end = _number(entry.get("end"), "end", optional=True)
        value = _number(entry.get("value"), "value", optional=True)
        tick = entry.get("applied_tick")
        tick = None if tick is None else int(_number(tick, "applied_tick", optional=False))
    except KeyError as err:
        return {}, f"missing key {err.args[0]}"
    except ValueError as err:
        return {}, str(err)
    robots = entry.get("robots") or []
    robots = [robots] if isinstance(robots, (str, int)) else list(robots)
    on_targets = kind in TARGET_FAULTS
    names = [
        f"target {r}" if on_targets else (f"robot_{robot_index(r)}" if robot_index(r) is not None else str(r))
        for r in robots
    ]
    label = kind + (" " + ",".join(n.replace("robot_", "r") for n in names) if names else "")
    if value is not None:
        label += f" ({value:g})"
    return {
        "kind": kind,
        "robots": robots,
        "names": names,
        "robot_indices": [] if on_targets else [robot_index(r) for r in robots],
        "start": start,
        "end": end,
        "value": value,
        "applied_tick": tick,
        "label": label,
    }, None


def out_of_swarm(faults: list[dict], dead: dict, tick_rate: float) -> list[tuple[int, float, float | None]]:
    """The (robot index, from, until) triples of :func:`metrics.working_mask`: a killed robot from
    its death (``dead_robots``; else the tick the kill was applied at; else its start), a frozen
    one from the tick it was applied at (else its start) to its end."""
    out = []
    for f in faults:
        if f["kind"] not in OUT_OF_SWARM:
            continue
        applied = f["applied_tick"] / tick_rate if f["applied_tick"] is not None and tick_rate > 0 else f["start"]
        for i, name in zip(f["robot_indices"], f["names"]):
            if i is None:
                continue
            if f["kind"] == "kill":
                died = m.finite_or_none(dead.get(name, dead.get(str(i))) if dead else None)
                out.append((i, died if died is not None else applied, None))
            else:
                out.append((i, applied, f["end"]))
    return out


def faults_section(run: Run, scenario, sv: dict, d: Derived) -> dict:
    """``report["faults"]``; fills ``d.faults`` (what the figures mark) and the working robots' series."""
    faults, dead, source, problems = read_faults(run, scenario)
    t = run.truth_t
    out: dict = {
        "source": source,
        "threshold": m.RECOVERY_THRESHOLD,
        "hold_s": m.RECOVERY_HOLD,
        "definition": (
            "recovery_s: seconds from the fault's start until the per-tick 95th percentile of the working robots' "
            f"lattice errors (eq. 1) is below {m.RECOVERY_THRESHOLD:g} and stays below it for {m.RECOVERY_HOLD:g} s "
            "past the fault's end (None: not recovered in the recording); working = in the world, not killed (from "
            "its death), not frozen (while frozen); the lattice of the working robots alone (dead or frozen bodies "
            "are not neighbours). recovery_mean_s: the same on the per-tick mean; recovery_with_bodies_s: the p95 "
            "of the working robots' errors on the lattice of every body in the world; converged_before_s: when the "
            "working robots' per-tick mean fell below 0.05 and stayed below it until the fault; below_to_the_end_s: "
            "from the fault until the p95 stays below the threshold to the end of the recording"
        ),
        "events": [],
        "dead_robots": dead,
    }
    if problems:
        out["problems"] = problems
    d.faults = []
    N = run.robot_count
    if not faults or not len(t) or N == 0:
        return out
    xy = run.robots[..., :2]
    present = np.isfinite(xy).all(axis=-1)
    working = m.working_mask(present, t, out_of_swarm(faults, dead, sv["tick_rate"]))
    errors, _ = m.lattice_errors(np.where(working[..., None], xy, np.nan), sv["d_u"], sv["d_max"])
    mean, p95 = m.per_tick_stats(errors)
    bodies = m.per_tick_stats(np.where(working, d.lattice_errors, np.nan))[1] if d.lattice_errors is not None else None
    d.working_lattice_mean, d.working_lattice_p95 = mean, p95
    d.recovery_threshold = m.RECOVERY_THRESHOLD
    clear = m.clearances(xy, np.zeros((len(t), 0, 2)), sv["robot_radius"], [], sv["arena"])["robot_robot"]
    iu = np.triu_indices(N, 1)
    for f in faults:
        start, end = f["start"], f["end"]
        rec = m.recovery_time(t, p95, start, end)
        after = t >= start
        until = after & (t <= start + rec) if rec is not None else after
        before = (t >= start - m.RECOVERY_HOLD) & (t < start)
        pre = t < start
        k0 = int(np.searchsorted(t, start - 1e-9))
        indices = [i for i in f["robot_indices"] if i is not None and i < N]
        pairs = np.isin(iu[0], indices) | np.isin(iu[1], indices)
        event = {
            **{k: f[k] for k in ("kind", "robots", "names", "robot_indices", "start", "end", "value", "applied_tick")},
            "label": f["label"],
            "applied_s": f["applied_tick"] / sv["tick_rate"] if f["applied_tick"] is not None else None,
            "recorded": bool(after.any()),
            "recovery_s": rec,
            "recovered_at_s": start + rec if rec is not None else None,
            # from when it stays below to the end of the recording (the settling, not the first return)
            "below_to_the_end_s": _below_to_the_end(t, p95, start),
            "recovery_mean_s": m.recovery_time(t, mean, start, end),
            "recovery_with_bodies_s": m.recovery_time(t, bodies, start, end) if bodies is not None else None,
            "peak_p95_after": m.window_stats(p95[until])["max"],
            "peak_mean_after": m.window_stats(mean[until])["max"],
            "p95_before": m.window_stats(p95[before])["mean"],
            "mean_before": m.window_stats(mean[before])["mean"],
            "converged_before_s": m.convergence_time(t[pre], mean[pre]) if pre.any() else None,
            "working_robots_before": int(working[k0 - 1].sum()) if k0 > 0 else None,
            "working_robots_after": int(working[min(k0, len(t) - 1)].sum()),
            "contacts_with_its_robots": int(m.collision_events(clear[after][:, pairs])[0])
            if indices and after.any()
            else None,
        }
        out["events"].append(event)
        d.faults.append(event)
    out["working_robots_final"] = int(working[-1].sum())
    return out


def _below_to_the_end(t: np.ndarray, values: np.ndarray, start: float) -> float | None:
    """Seconds from ``start`` until ``values`` stays below metrics.RECOVERY_THRESHOLD to the end of
    the recording (None when its last value is not below)."""
    after = t >= start - 1e-9
    settled = m.convergence_time(t[after], values[after], m.RECOVERY_THRESHOLD) if after.any() else None
    return None if settled is None else round(max(settled - start, 0.0), 9)
