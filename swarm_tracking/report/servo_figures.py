"""Servo figures of a recorded run: the paper's Fig. 15 and the image feature error over time.

Issue 5 / docs/architecture.md §7 ("servo: image feature error and velocity errors, the paper's Fig. 14
and 15"). Called by ``swarm_report`` (``report.cli.servo_figures``) as
``plot(run, derived, report, out_dir) -> list[Path]``; the bench (``bench/bench_servo.py``)
draws its own runs with :func:`plot_feature_velocity` and :func:`plot_feature_error`.

Sources in the bag:
- ``/robot_i/servo/status`` (diagnostic_msgs/DiagnosticArray, one status ``hybrid_servo`` per
  tick, KeyValues as written by ``nodes/hybrid_servo.py``): the mode, the image feature error
  the servo measured (pixels), and its estimates: the target velocity v_p_hat (base_link, m/s,
  from ``tracking/target_estimate``) and the point-feature velocity it causes (px/s). The report's
  loader (``report.load``) decodes that topic into ``run.robot[i]["servo/status"]``; when a run
  has none, it is read here from the bag with the same reader (``bag.reader.BagReader``) and
  rclpy deserializer.
- ground truth (``/world/robots``, ``/world/targets``) for the *true* point-feature velocity of
  Fig. 15. As for every metric (docs/architecture.md §7) this does not use the controller's code: the true
  target centre is projected with the scenario's pinhole camera (``camera`` section: width,
  hfov, mount_x, mount_z; target centre at its radius above the floor), and v_p is the central
  difference over one tick of that projection with the robot's pose held at tick k, i.e. the
  image motion caused by the target's own motion alone (choice: this is the quantity eq. 2's
  feed-forward compensates; the robot's share of the image motion is not in v_p). The target is
  the true one whose projection is nearest to the measured feature (within ``MATCH_PX``), so a
  tick without a measured feature, or one whose feature no true target explains, has no truth.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarm_tracking.core.camera import PinholeCamera, project_floor_points  # noqa: E402
from swarm_tracking.core.geometry import world_to_body  # noqa: E402
from swarm_tracking.core.scenario import Scenario  # noqa: E402

DPI = 110
#: a measured feature is matched to the true target projecting within this many pixels
MATCH_PX = 12.0
#: the feature-error figure's log axis: smaller errors (a centred blob measures exactly 0) drawn here
FLOOR_PX = 0.01
#: servo/status keys that are text, not numbers
TEXT_KEYS = ("mode", "strategy", "depth_source", "feedforward")
#: background colour per mode in the feature-error figure
MODE_COLOURS = {"ibvs": "#d9f0d3", "hybrid": "#d9f0d3", "pbvs": "#fde0c5", "search": "#e0e0e0", "idle": "#f0f0f0"}
STATUS_TOPIC = re.compile(r"^/robot_(\d+)/servo/status$")
STATUS_NAME = "hybrid_servo"


# ---------------------------------------------------------------------------------------------
# reading servo/status


def _columns(stamps: list[int], tables: list[dict]) -> dict[str, np.ndarray]:
    """Per-tick KeyValue dicts -> arrays (numbers as float, NaN when missing / unparsable)."""
    order = np.argsort(np.asarray(stamps, np.int64), kind="stable")
    stamps = np.asarray(stamps, np.int64)[order]
    tables = [tables[k] for k in order]
    keep = np.r_[True, stamps[1:] != stamps[:-1]] if len(stamps) else np.zeros(0, bool)  # one status per tick
    stamps, tables = stamps[keep], [tb for tb, k in zip(tables, keep) if k]
    out: dict[str, np.ndarray] = {"stamp": stamps, "t": stamps * 1e-9}
    keys = sorted({key for tb in tables for key in tb})
    for key in keys:
        if key in TEXT_KEYS:
            out[key] = np.array([tb.get(key, "") for tb in tables], dtype=object)
        else:
            column = np.full(len(tables), np.nan)
            for k, tb in enumerate(tables):
                try:
                    column[k] = float(tb.get(key, "nan"))
                except ValueError:
                    pass
            out[key] = column
    return out


def servo_status(run) -> dict[int, dict[str, np.ndarray]]:
    """robot index -> servo/status columns (``stamp`` ns, ``t`` s, one entry per KeyValue key)."""
    found: dict[int, tuple[list, list]] = {}
    decoded = {i: topics["servo/status"] for i, topics in getattr(run, "robot", {}).items() if "servo/status" in topics}
    for i, series in decoded.items():
        tables = [tb.get(STATUS_NAME, {}) for tb in series.values["table"]]
        found[i] = ([int(s) for s in series.stamp], tables)
    if not decoded:
        found = _read_status_from_bag(getattr(run, "path", None))
    return {i: _columns(*rows) for i, rows in sorted(found.items()) if rows[0]}


def _read_status_from_bag(path) -> dict[int, tuple[list, list]]:
    """servo/status rows read from the bag with the one tolerant reader (swarm_tracking.bag.reader:
    every file of a split bag, a truncated tail ends a file's stream)."""
    from swarm_tracking.bag.reader import BagReader

    rows: dict[int, tuple[list, list]] = {}
    if path is None:
        return rows
    reader = BagReader(path)
    cls = None
    for record in reader.messages():
        m = STATUS_TOPIC.match(record.topic)
        if m is None:
            continue
        if cls is None:
            from diagnostic_msgs.msg import DiagnosticArray
            from rclpy.serialization import deserialize_message

            cls = (DiagnosticArray, deserialize_message)
        try:
            msg = cls[1](record.data, cls[0])
        except Exception:  # noqa: BLE001 - a malformed message is left out
            continue
        table = next(({kv.key: kv.value for kv in s.values} for s in msg.status if s.name == STATUS_NAME), None)
        if table is None:
            continue
        stamps, tables = rows.setdefault(int(m.group(1)), ([], []))
        stamps.append(int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec))
        tables.append(table)
    return rows


# ---------------------------------------------------------------------------------------------
# ground truth: the point-feature velocity caused by the target's motion


def camera_of(scenario: Scenario | None) -> PinholeCamera:
    return PinholeCamera.from_config(scenario.camera.to_dict() if scenario is not None else {})


def project(rel: np.ndarray, height: np.ndarray, cam: PinholeCamera) -> np.ndarray:
    """(..., 2) base_link points at ``height`` above the floor -> (..., 2) pixels (u right, v down,
    about the principal point); NaN behind the camera (< 5 cm)."""
    return project_floor_points(rel, height, cam)


def _to_body(pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """World points (M, 2) into the frame of a robot at ``pose`` (x, y, yaw)."""
    return world_to_body(xy, pose[:2], pose[2])


def true_feature_velocity(run, i: int, status: dict, cam: PinholeCamera, target_height: np.ndarray) -> dict:
    """Per status tick: the matched true target's v_p (px/s), velocity in base_link (m/s) and
    image position (px, about the principal point)."""
    n = len(status["stamp"])
    vp = np.full((n, 2), np.nan)
    feature = np.full((n, 2), np.nan)
    vel = np.full((n, 2), np.nan)
    matched = np.full(n, -1)
    truth_ns = run.truth_ns
    if len(truth_ns) < 3 or run.target_count == 0:
        return {"vp": vp, "velocity": vel, "target": matched, "feature": feature}
    index = {int(s): k for k, s in enumerate(truth_ns)}
    u_meas = status.get("feature_u_err_px", np.full(n, np.nan))
    v_meas = status.get("feature_v_err_px", np.full(n, np.nan)) + status.get("desired_v_px", np.zeros(n))
    t = run.truth_t
    for row, stamp in enumerate(status["stamp"]):
        k = index.get(int(stamp))
        if (
            k is None
            or k == 0
            or k >= len(truth_ns) - 1
            or not (math.isfinite(u_meas[row]) and math.isfinite(v_meas[row]))
        ):
            continue
        pose = run.robots[k, i]
        now = project(_to_body(pose, run.targets[k, :, :2]), target_height, cam)
        dist = np.hypot(now[:, 0] - u_meas[row], now[:, 1] - v_meas[row])
        if not np.isfinite(dist).any() or np.nanmin(dist) > MATCH_PX:
            continue
        j = int(np.nanargmin(dist))
        ahead = project(_to_body(pose, run.targets[k + 1, j : j + 1, :2]), target_height[j : j + 1], cam)[0]
        behind = project(_to_body(pose, run.targets[k - 1, j : j + 1, :2]), target_height[j : j + 1], cam)[0]
        span = t[k + 1] - t[k - 1]
        vp[row] = (ahead - behind) / span
        world_v = (run.targets[k + 1, j, :2] - run.targets[k - 1, j, :2]) / span
        vel[row] = world_to_body(world_v, (0.0, 0.0), pose[2])[0]
        matched[row] = j
        feature[row] = now[j]
    return {"vp": vp, "velocity": vel, "target": matched, "feature": feature}


# ---------------------------------------------------------------------------------------------
# figures (shared with the bench)


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _shade_modes(ax, t: np.ndarray, modes) -> list:
    """Background spans per mode; returns legend handles for the modes present."""
    from matplotlib.patches import Patch

    if modes is None or not len(t):
        return []
    modes = list(modes)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.05
    start = 0
    for k in range(1, len(modes) + 1):
        if k == len(modes) or modes[k] != modes[start]:
            colour = MODE_COLOURS.get(modes[start])
            if colour:
                ax.axvspan(t[start], t[k - 1] + dt, color=colour, lw=0, zorder=0)
            start = k
    present = [m for m in ("hybrid", "ibvs", "pbvs", "search") if m in modes]
    return [Patch(color=MODE_COLOURS[m], label=f"mode {m}") for m in present]


def plot_feature_velocity(path: Path, panels: list[dict], title: str, faults: list | None = None) -> Path:
    """Fig. 15: per panel (a robot or a run) the true point-feature velocity v_p against the
    servo's estimate v_p_hat, u and v (px/s); with ``velocity_true`` / ``velocity_hat`` also the
    target velocity over the floor in base_link (m/s) that causes it.

    A panel: dict(label, t, vp_true (N, 2), vp_hat (N, 2), [t_velocity, velocity_true (N, 2),
    velocity_hat (N, 2)]). ``faults``: report["faults"]["events"], marked on every time axis."""
    from swarm_tracking.report.plots import fixed_layout, mark_faults, suptitle

    with_velocity = any(p.get("velocity_true") is not None for p in panels)
    cols = 2 if with_velocity else 1
    fig, axes = plt.subplots(len(panels), cols, figsize=(6.2 * cols, 3.1 * len(panels) + 0.8), squeeze=False)
    fixed_layout(fig, len(panels), cols)
    suptitle(fig, title)
    for r, p in enumerate(panels):
        ax = axes[r, 0]
        for c, (name, colour) in enumerate((("u", "tab:blue"), ("v", "tab:orange"))):
            ax.plot(p["t"], p["vp_true"][:, c], color=colour, lw=1.6, label=f"v_p,{name} true (ground truth)")
            ax.plot(p["t"], p["vp_hat"][:, c], color=colour, lw=1.2, ls="--", label=f"v_p,{name} estimate (servo)")
        ax.set_ylabel("point feature velocity (px/s)")
        ax.set_title(
            f"({chr(ord('a') + cols * r)}) {p['label']}: image velocity v_p caused by the target",
            fontsize=10,
            loc="left",
        )
        _limit(ax, np.r_[p["vp_true"].ravel(), p["vp_hat"].ravel()])
        mark_faults(ax, faults or [])
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7.5, loc="upper right", ncol=2)
        if with_velocity:
            ax = axes[r, 1]
            tv = p.get("t_velocity", p["t"])
            if p.get("velocity_true") is not None:
                for c, (name, colour) in enumerate((("x", "tab:green"), ("y", "tab:red"))):
                    ax.plot(tv, p["velocity_true"][:, c], color=colour, lw=1.6, label=f"v_t,{name} true")
                    ax.plot(
                        tv,
                        p["velocity_hat"][:, c],
                        color=colour,
                        lw=1.2,
                        ls="--",
                        label=f"v_t,{name} estimate (target_estimate)",
                    )
                _limit(ax, np.r_[p["velocity_true"].ravel(), p["velocity_hat"].ravel()])
            mark_faults(ax, faults or [])
            ax.set_ylabel("target velocity, base_link (m/s)")
            ax.set_title(
                f"({chr(ord('a') + cols * r + 1)}) {p['label']}: target velocity v_p_hat fed forward",
                fontsize=10,
                loc="left",
            )
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7.5, loc="upper right", ncol=2)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    return _save(fig, path)


def _limit(ax, values: np.ndarray) -> None:
    """y range from the 1st-99th percentile of the finite values (start-up transients clipped)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if len(v) < 2:
        return
    lo, hi = np.percentile(v, [1, 99])
    pad = max(0.15 * (hi - lo), 1e-3)
    ax.set_ylim(lo - pad, hi + pad)


def plot_feature_error(
    path: Path,
    panels: list[dict],
    title: str,
    ylabel: str = "image feature error |s - s_d| (px)",
    faults: list | None = None,
) -> Path:
    """Image feature error over time, log scale (values below ``FLOOR_PX`` drawn at it). A panel: dict(label, t,
    errors {name: (N,)}, [colours {name: colour}], [styles {name: line style}], [modes (N,) str:
    shaded in the background]). ``faults``: report["faults"]["events"], marked on every time axis."""
    from swarm_tracking.report.plots import fixed_layout, mark_faults, suptitle

    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.9 * len(panels) + 0.9), squeeze=False, sharex=True)
    suptitle(fig, title)
    for r, p in enumerate(panels):
        ax = axes[r, 0]
        handles = _shade_modes(ax, p["t"], p.get("modes"))
        for name, err in p["errors"].items():
            err = np.asarray(err, float)
            ax.plot(
                p["t"],
                np.maximum(err, FLOOR_PX),
                lw=1.1,
                label=name,
                color=p.get("colours", {}).get(name),
                ls=p.get("styles", {}).get(name, "-"),
            )
        ax.axhline(1.0, color="k", ls=":", lw=1.0, label="1 px")
        mark_faults(ax, faults or [])
        ax.set_yscale("log")
        finite = np.concatenate([np.asarray(e, float) for e in p["errors"].values()])
        finite = finite[np.isfinite(finite) & (finite > 0)]
        low = max(float(np.percentile(finite, 1)) / 2, FLOOR_PX) if len(finite) else FLOOR_PX
        ax.set_ylim(min(low, 0.5) * 0.8, max(float(finite.max()) * 1.5 if len(finite) else 10.0, 2.0))
        ax.set_ylabel(ylabel)
        ax.set_title(f"({chr(ord('a') + r)}) {p['label']}", fontsize=10, loc="left")
        ax.grid(True, which="both", alpha=0.25)
        lines, labels = ax.get_legend_handles_labels()
        ax.legend(
            lines + handles,
            labels + [h.get_label() for h in handles],
            fontsize=7.5,
            loc="upper left",
            bbox_to_anchor=(1.005, 1.0),
        )
    axes[-1, 0].set_xlabel("time (s)")
    # shared x: only the bottom panel has tick labels, so the panels sit closer than a grid's
    fixed_layout(fig, len(panels), 1, [ax.get_legend() for ax in axes[:, 0]], right=0.2, hspace=0.45)
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------
# the report's entry point


def _scenario(run, report: dict) -> Scenario | None:
    """The scenario the report used (its source: a file or a name given with --scenario, or the
    bag's scenario.yaml, or the default one); None (camera defaults) when none loads."""
    from swarm_tracking.report import compute as comp

    source = str(report.get("scenario", {}).get("source") or "")
    attempts = ([source] if source and not source.startswith("default scenario") else []) + [None]
    for override in attempts:
        try:
            return comp.scenario_for(run.path, override)[0]
        except Exception:  # noqa: BLE001 - next source, then the defaults
            continue
    return None


def _stats(values: np.ndarray) -> dict:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"mean": None, "rms": None, "p50": None, "p95": None, "max": None, "samples": 0}
    return {
        "mean": float(v.mean()),
        "rms": float(np.sqrt(np.mean(v * v))),
        "p50": float(np.percentile(v, 50)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
        "samples": int(len(v)),
    }


MEASURED = "measured by the robot (servo/status)"
TRUE = "true (ground-truth projection of the matched target)"


def plot(run, derived, report: dict, out_dir: Path, max_robots: int = 3) -> list[Path]:
    """Fig. 15 and the image feature error of a run into ``out_dir``; adds
    ``report["servo"]["image_feature_error"]`` and ``["feature_velocity"]`` (as :func:`summarize`).

    Figures show at most ``max_robots`` robots (Fig. 15) and twice that (feature error): those
    with the most ticks with a measured (and, for Fig. 15, matched) feature; titles say so."""
    analysis = _analyse(run, report)
    if analysis is None:
        return []
    errors, fig15 = analysis
    faults = (report.get("faults") or {}).get("events") or []
    out_dir = Path(out_dir)
    written = []
    shown = _most(errors, "seen", 2 * max_robots)
    note = (
        f"  ({len(shown)} of {len(errors)} robots: most ticks with the target in view)"
        if len(shown) < len(errors)
        else ""
    )
    written.append(
        plot_feature_error(
            out_dir / "servo_feature_error.png",
            shown,
            "Image feature error over time (servoed error; background: servo mode)" + note,
            faults=faults,
        )
    )
    chosen = _most([p for p in fig15 if p["samples"]], "samples", max_robots)
    if chosen:
        note = (
            f"  ({len(chosen)} of {len(fig15)} robots: most ticks with a matched target)"
            if len(chosen) < len(fig15)
            else ""
        )
        written.append(
            plot_feature_velocity(
                out_dir / "fig15_feature_velocity.png",
                chosen,
                "Fig. 15: point feature velocity v_p (ground truth) and its estimate v_p_hat" + note,
                faults,
            )
        )
    return written


def summarize(run, report: dict) -> None:
    """The numbers of :func:`plot` without drawing (for a report made without figures)."""
    _analyse(run, report)


def _analyse(run, report: dict):
    """Fill report["servo"] from servo/status and ground truth; return the figure panels
    (feature error, Fig. 15), or None without servo/status."""
    skipped = report.setdefault("skipped", [])
    status = servo_status(run)
    servo = report.setdefault("servo", {})
    if not status:
        skipped.append("Fig. 15 / image feature error: no /robot_i/servo/status in the bag")
        return None
    scenario = _scenario(run, report)
    cam = camera_of(scenario)
    radii = [float(t.radius) for t in scenario.targets] if scenario is not None else []
    heights = np.array((radii + [radii[-1] if radii else 0.15] * run.target_count)[: run.target_count], float)
    have_truth = len(run.truth_ns) >= 3 and run.target_count > 0

    summary: dict = {
        "definition": "feature_error_px of servo/status: the servoed image error the robot measured "
        "(u and v in ibvs, u alone in hybrid / pbvs) on ticks with a measured feature; "
        "true_*: the same error of the ground-truth projection of the matched target",
        "robots": {},
    }
    velocity: dict = {
        "definition": "v_p = image velocity of the tracked target's centre caused by its own motion; truth: "
        "central difference of its ground-truth projection with the robot pose held; estimate: "
        "servo/status vp_img_*_hat",
        "robots": {},
    }
    all_err, all_true, all_vp = [], [], []
    fig15, errors = [], []
    for i, s in status.items():
        n = len(s["t"])
        nan = np.full(n, np.nan)
        err = s.get("feature_error_px", nan)
        modes = s.get("mode", np.array([""] * n, dtype=object)).astype(str)
        kinds, counts = np.unique(modes, return_counts=True)
        entry = {
            **_stats(err),
            "mode_fraction": {k: float(c / n) for k, c in zip(kinds, counts)},
            "switches": int(np.nanmax(s["switches"])) if "switches" in s and np.isfinite(s["switches"]).any() else None,
        }
        panel = {
            "label": f"robot_{i}",
            "t": s["t"],
            "errors": {MEASURED: err},
            "modes": modes,
            "colours": {MEASURED: "tab:blue", TRUE: "tab:red"},
            "seen": int(np.isfinite(err).sum()),
        }
        all_err.append(err)
        if have_truth and run.robot_count > i:
            truth = true_feature_velocity(run, i, s, cam, heights)
            u, v = truth["feature"][:, 0], truth["feature"][:, 1] - s.get("desired_v_px", np.zeros(n))
            true_err = np.where(modes == "ibvs", np.hypot(u, v), np.abs(u))
            panel["errors"][TRUE] = true_err
            entry["true"] = _stats(true_err)
            all_true.append(true_err)
            hat = np.column_stack([s.get("vp_img_u_hat", nan), s.get("vp_img_v_hat", nan)])
            diff = truth["vp"] - hat
            ok = np.isfinite(diff).all(axis=1)
            velocity["robots"][f"robot_{i}"] = {
                "rmse_u_px_s": _rmse(diff[ok, 0]),
                "rmse_v_px_s": _rmse(diff[ok, 1]),
                "samples": int(ok.sum()),
            }
            all_vp.append(diff[ok])
            vel_hat = np.column_stack([s.get("vp_hat_x", nan), s.get("vp_hat_y", nan)])
            fig15.append(
                {
                    "label": f"robot_{i}",
                    "t": s["t"],
                    "vp_true": np.where(ok[:, None], truth["vp"], np.nan),
                    "vp_hat": np.where(ok[:, None], hat, np.nan),
                    "velocity_true": np.where(ok[:, None], truth["velocity"], np.nan),
                    "velocity_hat": np.where(ok[:, None], vel_hat, np.nan),
                    "samples": int(ok.sum()),
                }
            )
        summary["robots"][f"robot_{i}"] = entry
        errors.append(panel)
    if all_err:
        summary["all"] = _stats(np.concatenate(all_err))
    if all_true:
        summary["all_true"] = _stats(np.concatenate(all_true))
    servo["image_feature_error"] = summary
    servo["feature_velocity"] = velocity
    if all_vp and sum(len(d) for d in all_vp):
        d = np.concatenate(all_vp)
        velocity["all"] = {"rmse_u_px_s": _rmse(d[:, 0]), "rmse_v_px_s": _rmse(d[:, 1]), "samples": int(len(d))}
    else:
        skipped.append("Fig. 15: no tick with a measured feature matched to a true target (or no ground truth)")
    return errors, fig15


def _most(panels: list[dict], key: str, count: int) -> list[dict]:
    """The ``count`` panels with the largest ``key``, in robot order."""
    chosen = sorted(panels, key=lambda p: -p[key])[:count]
    return sorted(chosen, key=lambda p: int(p["label"].split("_")[1]))


def _rmse(values: np.ndarray) -> float | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if len(v) else None
