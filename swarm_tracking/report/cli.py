"""swarm_report: the metrics and figures of a recorded run (docs/architecture.md §7).

    swarm_report DIR [--out OUT] [--no-plots] [--scenario FILE] [--settle S] [--max-panels K] [--json-only]

DIR is a bag directory (metadata.yaml + .mcap, as swarm_record / swarm_launch --record write it)
or a bare .mcap file. The scenario is DIR/scenario.yaml (written by the launcher), else
``--scenario``, else the default scenario (the report says which). Prints a short table, writes
``report.json`` and the PNG figures into OUT (default DIR/report/). Exit status 0, or 2 when DIR
is not a readable bag or the scenario is invalid.

Also callable in-process: :func:`make_report`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from swarm_tracking.report import compute as comp
from swarm_tracking.report import rundir
from swarm_tracking.report.load import BagError, load_run


def make_report(
    bag: str | Path,
    out: str | Path | None = None,
    plots: bool = True,
    scenario: str | None = None,
    settle: float | None = None,
    max_panels: int = 9,
) -> dict:
    """Load the bag, compute the metrics, write report.json (and the figures) into ``out``
    (default bag/report/); return the report dict."""
    started = time.perf_counter()
    bag = Path(bag)
    run = load_run(bag)
    loaded = time.perf_counter()
    scen, source = comp.scenario_for(bag, scenario)
    report, derived = comp.compute(run, scen, source, settle)
    computed = time.perf_counter()
    out_dir = Path(out) if out is not None else rundir.default_out_dir(bag)
    out_dir.mkdir(parents=True, exist_ok=True)
    report["plots"] = []
    if plots:
        from swarm_tracking.report import plots as plotting

        sv = comp.scenario_values(scen)
        sv["target_radius"] = (sv["target_radius"] + [0.15] * run.target_count)[
            : max(run.target_count, len(sv["target_radius"]))
        ]
        written = plotting.all_plots(run, derived, report, sv, out_dir, max_panels)
        written += servo_figures(run, derived, report, out_dir)
        report["plots"] = [p.name for p in written]
    else:  # the servo figures' numbers without drawing them
        from swarm_tracking.report import servo_figures as servo_module

        servo_module.summarize(run, report)
    report["timing_s"] = {
        "load": round(loaded - started, 3),
        "metrics": round(computed - loaded, 3),
        "plots": round(time.perf_counter() - computed, 3),
    }
    rundir.write_report(out_dir, _jsonable(report))
    report["out"] = str(out_dir)
    return report


def servo_figures(run, derived, report: dict, out_dir: Path) -> list[Path]:
    """Fig. 15 and the image feature error: drawn by ``swarm_tracking.report.servo_figures.plot(run,
    derived, report, out_dir) -> list[Path]``, free to add its figures to ``report["servo"]`` (e.g.
    ``image_feature_error``)."""
    from swarm_tracking.report import servo_figures as module

    try:
        return [Path(p) for p in (module.plot(run, derived, report, out_dir) or [])]
    except Exception as err:  # noqa: BLE001 - one broken figure must not lose the rest of the report
        report["skipped"].append(f"Fig. 15 / image feature error: servo_figures failed: {type(err).__name__}: {err}")
        return []


def _jsonable(value):
    import math

    import numpy as np

    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, Path):
        return str(value)
    return value


def _f(value, fmt: str = ".3f", unit: str = "") -> str:
    return "-" if value is None else f"{value:{fmt}}{unit}"


def format_table(report: dict) -> str:
    """The short human-readable summary."""
    r, sc = report["run"], report["scenario"]
    lines = [
        f"swarm_report: {report['bag']}",
        f"  {r['ticks']} ticks, {r['sim_time']:.2f} s simulated, {r['robots']} robots, {r['targets']} targets"
        + (" (bag truncated: read up to the cut)" if r["truncated"] else ""),
        f"  scenario {sc['name']!r} from {sc['source']}: d_u {sc['d_u']:g} m, sensing boundary {sc['d_max']:g} m",
    ]
    if report.get("left_out"):
        lines.append(f"  left out of the bag: {report['left_out']['text']}")
    lat = report.get("lattice")
    if lat:
        a = lat["after"]
        conv = (
            f"converged at {lat['convergence_time']:.2f} s"
            if lat["convergence_time"] is not None
            else "never converged"
        )
        lines += [
            "",
            "lattice error sqrt(D_i/3)/d_u (eq. 1)",
            f"  {conv} (mean < {lat['threshold']:g} to the end); {lat['window']}:",
            f"  mean {_f(a['mean'])}  p95 {_f(a['p95'])}  max per-tick p95 {_f(a['p95_max'])}   "
            f"final mean {_f(lat['final']['mean'])} p95 {_f(lat['final']['p95'])}",
        ]
        if lat["isolated_robot_ticks"] or lat["single_link_robot_ticks"]:
            lines.append(
                f"  robot-ticks with one neighbour in range {lat['single_link_robot_ticks']}, with none "
                f"{lat['isolated_robot_ticks']}"
            )
    lines += fault_lines(report.get("faults") or {})
    tr = report.get("tracking")
    if tr:
        lines += [
            "",
            f"tracking ({tr['assignment']})",
            f"  {'target':<16} {'covered':>8} {'after':>7} {'centroid m':>11} {'p95':>7} {'final':>7} {'robots':>7}"
            f" {'nearest p95':>12}",
        ]
        for t in tr["targets"]:
            cd = t["centroid_distance"]
            lines.append(
                f"  {str(t['index']) + ' ' + t['appearance']:<16} {_f(t['coverage'], '.1%'):>8} "
                f"{_f(t['coverage_after'], '.1%'):>7} "
                f"{_f(cd['mean'], '.3f'):>11} {_f(cd['p95'], '.3f'):>7} {_f(t['centroid_distance_final'], '.3f'):>7} "
                f"{t['robots_assigned_mean']:7.2f} "
                f"{_f((t.get('nearest_robot_after_acquired') or {}).get('p95'), '.3f'):>12}"
            )
        lines.append(
            f"  nearest p95: the target's nearest robot (m), {comp.ACQUIRED_SETTLE:g} s after it first came in d_max"
        )
        if tr.get("declared_agreement") is not None:
            lines.append(
                "  robots' own target choice (tracking/target) agrees with ground truth: the nearest target within "
                f"d_max {tr['declared_agreement']:.1%}, the nearest-pair assignment (C.6) of every robot and target "
                f"{_f(tr.get('declared_agreement_assignment'), '.1%')}"
            )
    sf = report.get("safety")
    if sf:
        mc = sf["min_clearance"]
        lines += [
            "",
            f"safety: min clearance robot-robot {_f(mc['robot_robot'], '.3f', ' m')}, robot-wall "
            f"{_f(mc['robot_wall'], '.3f', ' m')}, robot-target {_f(mc['robot_target'], '.3f', ' m')}; "
            f"collisions {sf['collisions']}"
            + (f" {sf['collision_events']}" if sf["collisions"] else "")
            + f"; robot-target contacts {sf['target_contacts']}",
        ]
        wc = sf.get("world_contacts")
        if wc:
            lines.append(
                "  world_sim's own contact counters (every substep): "
                + ", ".join(f"{k.replace('_', '-')} {v}" for k, v in wc.items() if k != "source")
            )
    est = report.get("estimation")
    if est:
        lines += [
            "",
            "estimation: odom RMSE position "
            + _f(est.get("odom_position_rmse"), ".4f", " m")
            + ", yaw "
            + _f(est.get("odom_yaw_rmse"), ".4f", " rad")
            + "; target velocity RMSE "
            + _f(est.get("target_velocity_rmse"), ".4f", " m/s")
            + ", position "
            + _f(est.get("target_position_rmse"), ".3f", " m"),
        ]
        ratio = est.get("nekf_over_ekf") or {}
        if ratio:  # the estimator's shadow EKF of the same run (report section estimation)
            lines.append(
                "  NEKF / shadow EKF (same run): odom position "
                + _f(ratio.get("odom_position_rmse"), ".3f")
                + ", target velocity "
                + _f(ratio.get("target_velocity_rmse"), ".3f")
            )
    sv = report.get("servo", {}).get("rmse")
    if sv:
        lines.append(
            f"servo: velocity error RMSE (actual - cmd_vel) vx {sv['vx']:.4f} m/s, vy {sv['vy']:.4f} m/s, wz "
            f"{sv['wz']:.4f} rad/s"
        )
        chk = report["servo"].get("cmd_vel_tick_check")
        if chk:
            lines.append(f"  cmd_vel ticks checked against servo/status: {chk['mismatched']} of {chk['ticks']} differ")
    ife = (report.get("servo", {}).get("image_feature_error") or {}).get("all")
    if ife and ife.get("samples"):
        fv = (report["servo"].get("feature_velocity") or {}).get("all") or {}
        lines.append(
            f"servo: image feature error (servo/status) p50 {ife['p50']:.2f} px, p95 {ife['p95']:.2f} px"
            + (
                f"; Fig. 15 v_p estimate RMSE u {fv['rmse_u_px_s']:.2f}, v {fv['rmse_v_px_s']:.2f} px/s"
                if fv.get("samples")
                else ""
            )
        )
    cp = report.get("compute", {})
    if cp:
        lat_s = cp.get("latency_sensor_to_command_s")
        lines.append(
            "compute: real-time factor "
            + _f(cp.get("real_time_factor"), ".2f")
            + f" ({cp.get('real_time_factor_source', '-')})"
            + (
                f"; latency sensor -> wheels/command p50 {lat_s['p50'] * 1e3:.1f} ms, p95 {lat_s['p95'] * 1e3:.1f} ms"
                if lat_s
                else ""
            )
        )
        ws = cp.get("world_summary")
        if ws and ws.get("real_time_factor") is not None:
            lines.append(
                f"  world_sim summary: real-time factor {ws['real_time_factor']:.3f} over "
                f"{_f(ws.get('wall_time'), '.1f', ' s')} wall"
            )
        pr = cp.get("per_robot_process")
        if pr:
            lines.append(
                f"  per robot process ({pr['processes']}): CPU {_f(pr['cpu_seconds_mean'], '.1f', ' s')} "
                f"({_f(pr['cpu_ms_per_tick_mean'], '.2f', ' ms/tick')}), peak RSS "
                f"{_f(pr['max_rss_mb_mean'], '.0f', ' MB')} mean, "
                f"{_f(pr['max_rss_mb_max'], '.0f', ' MB')} max"
            )
        robots = cp.get("world_diagnostics", {}).get("robots", {})
        late = sum(int(v.get("late_ticks", 0)) for v in robots.values() if isinstance(v.get("late_ticks", 0), int))
        if robots:
            lines.append(
                f"  world_sim at {cp['world_diagnostics']['stamp']:.1f} s: late ticks {late}, contacts "
                f"{sum(int(v.get('contacts', 0)) for v in robots.values() if isinstance(v.get('contacts', 0), int))}"
            )
    if report.get("dropped"):
        lines.append("dropped messages: " + ", ".join(f"{k} {v}" for k, v in report["dropped"].items()))
    for note in report.get("notes", []):
        lines.append(f"note: {note}")
    for what in report.get("skipped", []):
        lines.append(f"not computed: {what}")
    if report.get("plots"):
        lines.append(f"figures: {', '.join(report['plots'])}")
    return "\n".join(lines)


def fault_lines(faults: dict) -> list[str]:
    """The faults table: each fault and its recovery time (report["faults"])."""
    events = faults.get("events") or []
    if not events:
        return []
    lines = [
        "",
        f"faults ({faults['source']}): recovery = working robots' lattice error p95 back below "
        f"{faults['threshold']:g} for {faults['hold_s']:g} s",
        f"  {'fault':<28} {'at s':>7} {'until':>7} {'working':>8} {'recovery s':>13} {'to the end':>11} "
        f"{'mean rec.':>10} {'p95 peak':>9} {'contacts':>9}",
    ]
    for e in events:
        rec = "not recovered" if e["recovery_s"] is None else f"{e['recovery_s']:.2f}"
        mean = "-" if e["recovery_mean_s"] is None else f"{e['recovery_mean_s']:.2f}"
        before = "-" if e["working_robots_before"] is None else str(e["working_robots_before"])
        contacts = "-" if e["contacts_with_its_robots"] is None else str(e["contacts_with_its_robots"])
        lines.append(
            f"  {e['label']:<28} {e['start']:7.2f} {_f(e['end'], '.2f'):>7} "
            f"{before + '->' + str(e['working_robots_after']):>8} {rec:>13} {_f(e['below_to_the_end_s'], '.2f'):>11} "
            f"{mean:>10} "
            f"{_f(e['peak_p95_after'], '.3f'):>9} {contacts:>9}"
        )
    lines.append(
        "  recovery: back below and staying below for the hold; to the end: staying below to the end of the recording; "
        "contacts: robot-robot contacts begun with the fault's robots after its start (ground truth)"
    )
    return lines


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="swarm_report",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("bag", help="bag directory (or .mcap file)")
    p.add_argument("--out", "-o", default=None, help="output directory (default: DIR/report)")
    p.add_argument("--no-plots", action="store_true", help="metrics only, no PNG figures")
    p.add_argument(
        "--scenario", default=None, help="scenario file or name (default: DIR/scenario.yaml, else the default scenario)"
    )
    p.add_argument(
        "--settle",
        type=float,
        default=None,
        help="s after which the lattice is judged when it never converges (default: half the run)",
    )
    p.add_argument("--max-panels", type=int, default=9, help="robots drawn in the per-robot figures (default 9)")
    p.add_argument("--json-only", action="store_true", help="print the report JSON instead of the table")
    return p.parse_args(argv)


def main(argv=None) -> int:
    options = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        report = make_report(
            options.bag,
            options.out,
            plots=not options.no_plots,
            scenario=options.scenario,
            settle=options.settle,
            max_panels=max(1, options.max_panels),
        )
    except BagError as err:
        print(f"swarm_report: {err}", file=sys.stderr)
        return 2
    except ValueError as err:  # ScenarioError and friends: one line, no traceback
        print(f"swarm_report: {err}", file=sys.stderr)
        return 2
    if options.json_only:
        print(json.dumps(_jsonable({k: v for k, v in report.items() if k != "topics"}), indent=2))
    else:
        print(format_table(report))
        print(f"wrote {Path(report['out']) / 'report.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
