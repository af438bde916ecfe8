"""The safety section: clearances and collision events (docs/architecture.md §7)."""

from __future__ import annotations

import numpy as np

from swarm_tracking.report import metrics as m
from swarm_tracking.report import rundir
from swarm_tracking.report.load import Run


def safety(run: Run, xy: np.ndarray, gxy: np.ndarray, sv: dict) -> dict:
    """``report["safety"]`` from robots ``xy`` (T, N, 2) and targets ``gxy`` (T, M, 2) (surface gaps,
    contacts begun), with world_sim's own contact counters where the run left them."""
    M = run.target_count
    cl = m.clearances(xy, gxy, sv["robot_radius"], sv["target_radius"][:M], sv["arena"])
    counts_by_kind = {k: m.collision_events(v) for k, v in cl.items()}
    out = {
        "min_clearance": {k: m.min_or_none(v) for k, v in cl.items()},
        "collision_events": {k: v[0] for k, v in counts_by_kind.items()},
        "collision_ticks": {k: v[1] for k, v in counts_by_kind.items()},
        "collisions": int(counts_by_kind["robot_robot"][0] + counts_by_kind["robot_wall"][0]),
        "target_contacts": int(counts_by_kind["robot_target"][0]),
        "definition": f"clearance = surface gap (m) at the recorded ticks; a collision is a robot-robot or "
        "robot-wall contact "
        f"beginning (docs/architecture.md §7: clearance < 0; world_sim resolves overlaps, so a contact shows as "
        "clearance 0: "
        f"counted below {m.CONTACT_TOLERANCE:g} m); robot-target contacts are counted apart",
    }
    world = world_contacts(run)
    if world is not None:
        out["world_contacts"] = world

    return out


def world_contacts(run: Run) -> dict | None:
    """world_sim's own contact counters (every substep, so also contacts begun and ended between
    two recorded ticks): from summary.json beside the bag, else the last /diagnostics total."""
    summary = rundir.read_summary(run.path)
    if isinstance(summary, dict) and summary.get("robots"):
        totals = {"robot_robot": 0, "robot_wall": 0, "robot_target": 0}
        for r in summary["robots"]:
            c = r.get("contacts") or {}
            totals["robot_robot"] += int(c.get("robot", 0))
            totals["robot_wall"] += int(c.get("wall", 0))
            totals["robot_target"] += int(c.get("target", 0))
        totals["robot_robot"] //= 2  # counted once per robot of the pair
        return {**totals, "source": "summary.json (world_sim)"}
    if run.diagnostics:
        last = run.diagnostics[-1][1]
        total = sum(
            int(kv.get("contacts", 0))
            for name, kv in last.items()
            if name.startswith("world_sim: ") and str(kv.get("contacts", "0")).isdigit()
        )
        return {"all_kinds": total, "source": "/diagnostics (world_sim, last report; all kinds)"}
    return None
