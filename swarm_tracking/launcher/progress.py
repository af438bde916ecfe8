"""The launcher's progress line: simulated time, live real-time factor, time left (pure text)."""

from __future__ import annotations


def progress_line(sim_time: float, duration: float, wall_elapsed: float, width: int = 30) -> str:
    """``sim  12.3 / 60.0 s [#######.......]  20 %  RTF 1.84  ETA 26 s``.

    The real-time factor is simulated over wall seconds since the first tick; the ETA assumes it
    holds.
    """
    fraction = min(max(sim_time / duration, 0.0), 1.0) if duration > 0 else 1.0
    filled = int(round(fraction * width))
    rtf = sim_time / wall_elapsed if wall_elapsed > 0 else 0.0
    eta = (duration - sim_time) / rtf if rtf > 0 else float("inf")
    eta_text = f"{eta:4.0f} s" if eta != float("inf") else "   - "
    return (
        f"sim {sim_time:6.1f} / {duration:.1f} s [{'#' * filled}{'.' * (width - filled)}] {100 * fraction:3.0f} %"
        f"  RTF {rtf:5.2f}  ETA {eta_text}"
    )


def milestones_passed(previous: float, current: float, duration: float, step: float = 0.1) -> bool:
    """True when ``current`` crossed a multiple of ``step * duration`` since ``previous`` (for
    logs that are not a terminal: one progress line every 10 %)."""
    if duration <= 0:
        return False
    return int(current / (step * duration) + 1e-9) > int(previous / (step * duration) + 1e-9)
