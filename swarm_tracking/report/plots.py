"""The report's PNG figures (matplotlib, Agg backend): the paper's Fig. 9-14 and 16 from a bag,
plus the arena trajectories, the lattice error over time and the tracking distances.

Per-robot figures are small multiples, one panel per robot (the paper's (a), (b), (c)), at most
``max_panels`` robots (the first ones; the title says so when robots are left out). One colour
per robot in the shared-axis figures. Every function returns the written path, or None when the
bag lacks what it draws.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from swarm_tracking.report.compute import Derived  # noqa: E402
from swarm_tracking.report.load import Run  # noqa: E402

WHEEL_COLOURS = ("tab:blue", "tab:orange", "tab:green")
DPI = 110


def robot_colour(i: int):
    cmap = plt.get_cmap("tab10" if i < 10 else "tab20")
    return cmap(i % cmap.N)


def target_colour(name: str):
    return name if name in matplotlib.colors.CSS4_COLORS else "black"


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


#: margins of a fixed layout (inches): room for the tick labels and axis label at the left and
#: bottom of a panel, the panel's title above it, and the figure's title (:func:`fixed_layout`)
LEFT_IN, RIGHT_IN, BOTTOM_IN, TOP_IN, WSPACE_IN, HSPACE_IN = 0.8, 0.15, 0.55, 0.6, 0.85, 0.75


def fixed_layout(
    fig,
    rows: int,
    cols: int,
    legends=(),
    left=LEFT_IN,
    right=RIGHT_IN,
    bottom=BOTTOM_IN,
    top=TOP_IN,
    wspace=WSPACE_IN,
    hspace=HSPACE_IN,
) -> None:
    """Place a figure's grid of panels by fixed margins in inches (``wspace``, ``hspace``: the gaps
    between panels), plus the widest of ``legends`` (placed outside the axes, to their right) on
    the right. Why not matplotlib's constrained layout: it measures every tick label of every
    panel to place them, two passes before the drawing measures them again, and that was a third of
    the small-multiple figures' CPU (the main job's report: its 7-panel figures and the servo figures
    4.2 -> 2.9 s of CPU, the same figures in the same size). Constrained layout stays for the
    one-panel figures, whose legends beside the axes vary with the run (cheap: one axes)."""
    width, height = fig.get_size_inches()
    if legends:
        renderer = fig.canvas.get_renderer()
        right += max(leg.get_window_extent(renderer).width for leg in legends) / fig.dpi
    panel_w = (width - left - right - (cols - 1) * wspace) / cols
    panel_h = (height - bottom - top - (rows - 1) * hspace) / rows
    fig.subplots_adjust(
        left=left / width,
        right=1 - right / width,
        bottom=bottom / height,
        top=1 - top / height,
        wspace=wspace / panel_w if cols > 1 else 0.0,
        hspace=hspace / panel_h if rows > 1 else 0.0,
    )


def suptitle(fig, text: str, fontsize: float = 12) -> None:
    """The figure's title in the top margin of :func:`fixed_layout`, a fixed 0.1 in from the top edge
    (matplotlib's default is a fraction of the height: in a tall figure it met the panels' titles)."""
    fig.suptitle(text, fontsize=fontsize, y=1 - 0.1 / fig.get_figheight(), va="top")


def _grid(indices: list[int], max_panels: int, title: str, panel_w=4.6, panel_h=2.9, sharex=True):
    shown = indices[:max_panels]
    n = len(shown)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(panel_w * cols + 0.4, panel_h * rows + 0.9),
        sharex=sharex,
        squeeze=False,
    )
    fixed_layout(fig, rows, cols)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    for ax in axes.ravel()[:n]:  # shared x: a panel above a hidden one still needs its tick labels
        ax.xaxis.set_tick_params(labelbottom=True)
    left_out = len(indices) - n
    suptitle(fig, title + (f"  (first {n} of {len(indices)} robots)" if left_out > 0 else ""))
    return fig, [axes.ravel()[k] for k in range(n)], shown


#: one colour per fault kind (issue 11), on every time axis
FAULT_COLOURS = {
    "kill": "crimson",
    "freeze": "deepskyblue",
    "ir_dropout": "darkorange",
    "camera_dropout": "goldenrod",
    "noise": "purple",
    "target_speed": "magenta",
    "add": "forestgreen",
}


def mark_faults(ax, faults: list[dict], legend: bool = False) -> None:
    """Each fault of report["faults"]["events"] on a time axis: a vertical line at its start, a
    light span to its end when it has one, and its label (kind and robots) along the line;
    ``legend``: also an entry in the axes' legend."""
    from matplotlib.transforms import blended_transform_factory

    if not faults:
        return
    along = blended_transform_factory(ax.transData, ax.transAxes)
    for f in faults:
        colour = FAULT_COLOURS.get(f["kind"], "0.3")
        start, end = f["start"], f.get("end")
        span = f" - {end:g} s" if end is not None else " s"
        ax.axvline(
            start,
            color=colour,
            lw=1.4,
            ls="-",
            alpha=0.9,
            zorder=1.5,
            label=f"fault {f['label']} at {start:g}{span}" if legend else None,
        )
        if end is not None and end > start:
            ax.axvspan(start, end, color=colour, alpha=0.12, lw=0, zorder=0.5)
        ax.text(
            start,
            0.98,
            " " + f["label"],
            transform=along,
            rotation=90,
            va="top",
            ha="right",
            fontsize=7,
            color=colour,
            clip_on=True,
        )


def _panel_label(ax, k: int, i: int) -> None:
    ax.set_title(f"({chr(ord('a') + k) if k < 26 else k}) robot_{i}", fontsize=10, loc="left")
    ax.grid(True, alpha=0.3)


# ---------------------------------------------------------------------------------------------


def trajectories(
    run: Run,
    names: list[str],
    radius: float,
    arena: tuple[float, float],
    target_radius: list[float],
    path: Path,
    faults: list | None = None,
) -> Path | None:
    if not len(run.truth_t) or run.robot_count == 0:
        return None
    w, h = arena
    fig, ax = plt.subplots(figsize=(8.2, 6.6), constrained_layout=True)
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=1.5, ec="0.3"))
    for i in range(run.robot_count):
        xy = run.robots[:, i, :2]
        c = robot_colour(i)
        ax.plot(xy[:, 0], xy[:, 1], color=c, lw=1.4, label=f"robot_{i}")
        first = int(np.argmax(np.isfinite(xy).all(axis=1)))  # an added robot starts where it appears
        ax.plot(xy[first, 0], xy[first, 1], "o", mfc="none", mec=c, ms=6)
        ax.add_patch(Circle(tuple(xy[-1]), radius, color=c, alpha=0.55))
        yaw = run.robots[-1, i, 2]
        ax.plot(
            [xy[-1, 0], xy[-1, 0] + radius * math.cos(yaw)],
            [xy[-1, 1], xy[-1, 1] + radius * math.sin(yaw)],
            color="k",
            lw=1,
        )
    for j in range(run.target_count):
        g = run.targets[:, j, :2]
        name = names[j] if j < len(names) else f"target {j}"
        c = target_colour(name)
        ax.plot(g[:, 0], g[:, 1], ls="--", color=c, lw=1.6, label=f"target {j} ({name})")
        ax.plot(g[0, 0], g[0, 1], "s", mfc="none", mec=c, ms=7)
        r = target_radius[j] if j < len(target_radius) else 0.15
        ax.add_patch(Circle(tuple(g[-1]), r, fc=c, ec="k", lw=0.8))
    for f in faults or []:  # where each faulted robot was when its fault began
        k = min(int(np.searchsorted(run.truth_t, f["start"] - 1e-9)), len(run.truth_t) - 1)
        for i in f.get("robot_indices") or []:
            if i is None or not 0 <= i < run.robot_count or not np.isfinite(run.robots[k, i, :2]).all():
                continue
            x, y = run.robots[k, i, :2]
            colour = FAULT_COLOURS.get(f["kind"], "0.3")
            ax.plot(x, y, "X", color=colour, mec="k", mew=0.6, ms=10, zorder=5)
            ax.annotate(
                f"{f['kind']} {f['start']:g} s",
                (x, y),
                xytext=(5, 5),
                textcoords="offset points",
                fontsize=7,
                color=colour,
            )
    ax.plot([], [], "o", mfc="none", mec="0.3", label="robot start")
    if run.target_count:
        ax.plot([], [], "s", mfc="none", mec="0.3", label="target start")
    ax.plot([], [], "o", color="0.3", alpha=0.55, ms=9, label="end (body, heading)")
    ax.set_xlim(-0.2, w + 0.2)
    ax.set_ylim(-0.2, h + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.set_title(f"Arena trajectories of robots and targets, {run.truth_t[-1] - run.truth_t[0]:.1f} s")
    ax.grid(True, alpha=0.25)
    ax.legend(
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=8,
        ncol=1 if run.robot_count + run.target_count < 20 else 2,
    )
    return _save(fig, path)


def lattice_error(d: Derived, threshold: float, path: Path) -> Path | None:
    if d.lattice_errors is None:
        return None
    fig, ax = plt.subplots(figsize=(10, 4.8), constrained_layout=True)
    n = d.lattice_errors.shape[1]
    for i in range(n):  # one thin colour per robot (as in the other figures); grey beyond 20
        colour = robot_colour(i) if n <= 20 else "0.6"
        ax.plot(
            d.t,
            d.lattice_errors[:, i],
            color=colour,
            lw=0.7,
            alpha=0.55,
            label=(f"robot_{i}" if n <= 20 else ("per robot" if i == 0 else None)),
        )
    ax.plot(d.t, d.lattice_mean, color="k", lw=2.0, label="mean over robots")
    ax.plot(d.t, d.lattice_p95, color="k", ls="--", lw=1.5, label="95th percentile over robots")
    ax.axhline(threshold, color="tab:green", ls="-.", lw=1.4, label=f"convergence threshold {threshold:g}")
    if d.faults and d.working_lattice_p95 is not None:
        ax.plot(d.t, d.working_lattice_p95, color="tab:brown", lw=1.8, label="p95 over working robots (their lattice)")
        ax.plot(d.t, d.working_lattice_mean, color="tab:brown", lw=1.2, ls="--", label="mean over working robots")
        ax.axhline(
            d.recovery_threshold,
            color="tab:brown",
            ls=":",
            lw=1.4,
            label=f"recovery threshold {d.recovery_threshold:g}",
        )
        for f in d.faults:
            if f.get("recovered_at_s") is not None:
                ax.plot(
                    f["recovered_at_s"],
                    d.recovery_threshold,
                    "v",
                    color=FAULT_COLOURS.get(f["kind"], "0.3"),
                    ms=8,
                    label=f"{f['label']}: recovered after {f['recovery_s']:.1f} s",
                )
        mark_faults(ax, d.faults, legend=True)
    if d.convergence_time is not None:
        ax.axvline(
            d.convergence_time, color="tab:blue", ls=":", lw=1.5, label=f"converged at {d.convergence_time:.2f} s"
        )
    elif d.window_start is not None:
        ax.axvline(
            d.window_start,
            color="tab:purple",
            ls=":",
            lw=1.5,
            label=f"never converged; judged from {d.window_start:.1f} s",
        )
    shown = (
        d.lattice_errors
        if not d.faults or d.working_lattice_p95 is None
        else np.c_[d.lattice_errors, d.working_lattice_p95]
    )
    finite = shown[np.isfinite(shown)]
    top = float(finite.max()) if finite.size else 1.0
    ax.set_ylim(0, min(max(top * 1.05, 2 * threshold), 2.0))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("lattice error sqrt(D_i/3) / d_u  (-)")
    ax.set_title("Lattice error over time (eq. 1, from ground truth; one neighbour in range: |d - d_u| / d_u)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)


def neighbour_distance(d: Derived, d_u: float, path: Path) -> Path | None:
    if not d.neighbour_distance:
        return None
    fig, ax = plt.subplots(figsize=(9, 4.6), constrained_layout=True)
    for i, (t, dist) in sorted(d.neighbour_distance.items()):
        missing = float(np.mean(~np.isfinite(dist))) if len(dist) else 1.0
        note = f" (no robot s1 {missing:.0%} of ticks)" if missing >= 0.005 else ""
        ax.plot(t, dist, color=robot_colour(i), lw=1.2, label=f"robot_{i}{note}")
    ax.axhline(d_u, color="k", ls="--", lw=1.2, label=f"d_u = {d_u:g} m")
    mark_faults(ax, d.faults, legend=True)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("|r_i - r_s1| (m)")
    ax.set_title(f"Fig. 9: distance between r_i and r_s1\nsource: {d.neighbour_source}", fontsize=11)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)


def tracking(d: Derived, names: list[str], d_max: float, report: dict, path: Path) -> Path | None:
    """Per target: the distance to its nearest robot against the sensing boundary (the coverage
    measure) and the distance to the centroid of the robots assigned to it."""
    if d.nearest_robot_distance is None or not d.nearest_robot_distance.shape[1]:
        return None
    targets = report.get("tracking", {}).get("targets", [])
    fig, (a, b) = plt.subplots(2, 1, figsize=(10, 6.4), sharex=True, constrained_layout=True)
    for j in range(d.nearest_robot_distance.shape[1]):
        name = names[j] if j < len(names) else f"target {j}"
        c = target_colour(name)
        cov = targets[j]["coverage"] if j < len(targets) and targets[j].get("coverage") is not None else None
        a.plot(
            d.t,
            d.nearest_robot_distance[:, j],
            color=c,
            lw=1.3,
            label=f"target {j} ({name})" + (f": covered {cov:.0%} of the time" if cov is not None else ""),
        )
        b.plot(d.t, d.centroid_distance[:, j], color=c, lw=1.3, label=f"target {j} ({name})")
    a.axhline(d_max, color="k", ls="--", lw=1.2, label=f"sensing boundary d_max = {d_max:g} m")
    a.set_ylabel("target to nearest robot (m)")
    a.set_title("Tracking: is each target within some robot's sensing boundary?", fontsize=11)
    b.set_ylabel("target to centroid of\nits robots (m)")
    b.set_xlabel("time (s)")
    b.set_title(
        "Distance from each target to the centroid of the robots assigned to it (gaps: no robot assigned)", fontsize=11
    )
    for ax in (a, b):
        ax.grid(True, alpha=0.3)
        ax.set_ylim(bottom=0)
        mark_faults(ax, d.faults, legend=ax is a)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)


def _wheel_figure(
    series: dict, title: str, ylabel: str, path: Path, max_panels: int, faults: list | None = None
) -> Path | None:
    if not series:
        return None
    fig, axes, shown = _grid(sorted(series), max_panels, title)
    for k, (ax, i) in enumerate(zip(axes, shown)):
        t, values = series[i]
        for w in range(values.shape[1]):
            ax.plot(t, values[:, w], color=WHEEL_COLOURS[w % 3], lw=1.0, label=f"wheel {w}")
        _panel_label(ax, k, i)
        mark_faults(ax, faults or [])
        ax.set_xlabel("time (s)")
        ax.set_ylabel(ylabel)
    axes[0].legend(fontsize=8, loc="best")
    return _save(fig, path)


def torques(d: Derived, path: Path, max_panels: int = 9) -> Path | None:
    return _wheel_figure(
        d.torques, f"Fig. 10: wheel torques, {d.torque_source}", "torque (N m)", path, max_panels, d.faults
    )


def wheel_speeds(d: Derived, path: Path, max_panels: int = 9) -> Path | None:
    return _wheel_figure(
        d.wheel_speeds, "Fig. 13: wheel speeds (wheels/state)", "wheel speed (rad/s)", path, max_panels, d.faults
    )


def velocity_component(d: Derived, axis: int, path: Path, max_panels: int = 9) -> Path | None:
    """Fig. 11 (axis 0, v_x) and Fig. 12 (axis 1, v_y): desired (cmd_vel) against actual (ground
    truth body velocity)."""
    keys = sorted(set(d.desired) & set(d.actual))
    if not keys:
        return None
    comp = "xy"[axis]
    fig, axes, shown = _grid(
        keys, max_panels, f"Fig. {11 + axis}: desired and actual velocity along {comp} (base_link)"
    )
    for k, (ax, i) in enumerate(zip(axes, shown)):
        ta, va = d.actual[i]
        td, vd = d.desired[i]
        # desired underneath, wide and light; actual on top, thin: both stay visible where they agree
        ax.plot(td, vd[:, axis], color="0.55", lw=2.4, alpha=0.8, label=f"desired v_{comp}d (cmd_vel)")
        ax.plot(ta, va[:, axis], color=robot_colour(i), lw=0.9, label=f"actual v_{comp}a (ground truth)")
        _panel_label(ax, k, i)
        mark_faults(ax, d.faults)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"v_{comp} (m/s)")
    axes[0].legend(fontsize=7, loc="best")
    return _save(fig, path)


def velocity_errors(d: Derived, path: Path, max_panels: int = 9) -> Path | None:
    if not d.velocity_error:
        return None
    fig, axes, shown = _grid(sorted(d.velocity_error), max_panels, "Fig. 14: velocity errors, actual - desired")
    labels = ("e_x = v_xa - v_xd (m/s)", "e_y = v_ya - v_yd (m/s)", "e_θ = ω_a - ω_d (rad/s)")
    for k, (ax, i) in enumerate(zip(axes, shown)):
        t, e = d.velocity_error[i]
        for c in range(3):
            ax.plot(t, e[:, c], color=WHEEL_COLOURS[c], lw=1.0, label=labels[c])
        _panel_label(ax, k, i)
        mark_faults(ax, d.faults)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("error (m/s; rad/s for e_θ)")
    axes[0].legend(fontsize=7, loc="best")
    return _save(fig, path)


def desired_trajectory(run: Run, d: Derived, path: Path, max_panels: int = 9) -> Path | None:
    keys = sorted(d.desired_path)
    if not keys:
        return None
    fig, axes, shown = _grid(
        keys,
        max_panels,
        "Fig. 16: desired (cmd_vel integrated) and actual trajectory",
        panel_w=4.2,
        panel_h=4.0,
        sharex=False,
    )
    for k, (ax, i) in enumerate(zip(axes, shown)):
        actual = run.robots[:, i, :2]
        desired = d.desired_path[i]
        ax.plot(actual[:, 0], actual[:, 1], color=robot_colour(i), lw=1.5, label="actual (ground truth)")
        ax.plot(desired[:, 0], desired[:, 1], color="k", ls="--", lw=1.0, label="desired")
        ax.plot(actual[0, 0], actual[0, 1], "o", mfc="none", mec="k", ms=6, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        _panel_label(ax, k, i)
        ax.set_xlabel("x (m, world)")
        ax.set_ylabel("y (m, world)")
    axes[0].legend(fontsize=7, loc="best")
    return _save(fig, path)


def all_plots(run: Run, d: Derived, report: dict, sv: dict, out: Path, max_panels: int = 9) -> list[Path]:
    """Every figure the bag supports, into ``out``; returns the written paths."""
    out.mkdir(parents=True, exist_ok=True)
    names = [t["appearance"] for t in report.get("tracking", {}).get("targets", [])] or sv["target_names"]
    made = [
        trajectories(
            run, names, sv["robot_radius"], sv["arena"], sv["target_radius"], out / "trajectories.png", d.faults
        ),
        lattice_error(d, report.get("lattice", {}).get("threshold", 0.05), out / "lattice_error.png"),
        tracking(d, names, sv["d_max"], report, out / "tracking.png"),
        neighbour_distance(d, sv["d_u"], out / "fig09_neighbour_distance.png"),
        torques(d, out / "fig10_wheel_torques.png", max_panels),
        velocity_component(d, 0, out / "fig11_velocity_x.png", max_panels),
        velocity_component(d, 1, out / "fig12_velocity_y.png", max_panels),
        wheel_speeds(d, out / "fig13_wheel_speeds.png", max_panels),
        velocity_errors(d, out / "fig14_velocity_errors.png", max_panels),
        desired_trajectory(run, d, out / "fig16_trajectory.png", max_panels),
    ]
    return [p for p in made if p is not None]
