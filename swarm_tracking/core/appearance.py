"""Target appearance classes: the colours the world paints and the camera looks for.

One table for both sides, so the renderer (world_sim) and the detector (camera node) agree on
what "red" means. Scenery (floor, walls, robots) is kept unsaturated so that saturation alone
separates targets from everything else.
"""

from __future__ import annotations

#: appearance class name -> (class id published in camera/features, RGB colour)
TARGET_APPEARANCES: dict[str, tuple[int, tuple[int, int, int]]] = {
    "red": (0, (220, 30, 30)),
    "green": (1, (30, 200, 40)),
    "blue": (2, (30, 60, 220)),
    "yellow": (3, (230, 210, 20)),
    "magenta": (4, (210, 30, 200)),
    "cyan": (5, (20, 200, 210)),
}

#: Scenery colours (RGB), all of low saturation.
FLOOR_RGB = (110, 105, 100)
CEILING_RGB = (225, 225, 225)
WALL_RGB = (185, 180, 170)
ROBOT_RGB = (55, 55, 60)
ROBOT_TOP_RGB = (85, 85, 90)


def appearance_id(name: str) -> int:
    """Class id of an appearance name; KeyError names the known ones."""
    try:
        return TARGET_APPEARANCES[name][0]
    except KeyError:
        known = ", ".join(TARGET_APPEARANCES)
        raise KeyError(f"unknown appearance {name!r} (known: {known})") from None


def appearance_rgb(name: str) -> tuple[int, int, int]:
    return TARGET_APPEARANCES[name][1]
