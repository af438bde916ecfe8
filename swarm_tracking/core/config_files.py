"""Where the package's config/ lives and what its YAML comments say.

Every config YAML documents a key by the comment after its value; that comment is the ROS
parameter's description, and a leading ``[lo, hi]`` in it is the parameter's range. One place
for a parameter's default, meaning and range.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import yaml

SOURCE_CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
_RANGE = re.compile(r"^\[\s*([-+0-9.eE]+)\s*,\s*([-+0-9.eE]+)\s*\]\s*(.*)$")


def config_dir() -> Path:
    """config/ in a source tree (editable install), a colcon install, or a pip install."""
    candidates = [SOURCE_CONFIG_DIR]
    try:  # colcon / ament install: share/swarm_tracking/config
        from ament_index_python.packages import get_package_share_directory

        candidates.insert(0, Path(get_package_share_directory("swarm_tracking")) / "config")
    except Exception:  # noqa: BLE001 - not installed through ament: fall through
        pass
    candidates.append(Path(sys.prefix) / "share" / "swarm_tracking" / "config")
    for candidate in candidates:
        if (candidate / "default.yaml").is_file():
            return candidate
    raise FileNotFoundError("config/default.yaml not found in: " + ", ".join(map(str, candidates)))


def yaml_key_comments(path: Path) -> dict[str, str]:
    """Dotted key -> the trailing comment of its line (nesting by indentation)."""
    comments: dict[str, str] = {}
    stack: list[tuple[int, str]] = []
    for line in Path(path).read_text().splitlines():
        match = re.match(r"^(\s*)([A-Za-z_/*][\w/*]*):\s*([^#]*?)\s*(?:#\s*(.*))?$", line)
        if not match:
            continue
        indent, key, value, comment = len(match[1]), match[2], match[3], match[4]
        while stack and stack[-1][0] >= indent:
            stack.pop()
        dotted = ".".join([k for _, k in stack] + [key])
        if comment:
            comments[dotted] = comment
        if value == "":
            stack.append((indent, key))
    return comments


def description_and_range(comment: str) -> tuple[str, tuple[float, float] | None]:
    """Split ``"[0.0, 5.0] m/s, the speed limit"`` into its text and its range."""
    match = _RANGE.match(comment or "")
    if not match:
        return comment, None
    low, high = match[1], match[2]
    as_number = (lambda s: int(s)) if all(re.fullmatch(r"[-+]?\d+", s) for s in (low, high)) else float
    return comment, (as_number(low), as_number(high))


def node_section(node_name: str) -> str:
    """The params-file key of a node in any namespace: ``/**/target_tracker``. rclpy matches a
    plain ``target_tracker:`` key against the full name only, never ``/robot_0/target_tracker``."""
    return f"/**/{node_name}"


def node_parameter_defaults(
    node_name: str, file_name: str = "robot.yaml"
) -> dict[str, tuple[object, str, tuple | None]]:
    """A node's parameters from a --params-file YAML in config/: the ``/**`` section merged with
    the node's own (``/**/node_name``, or a plain ``node_name``). name -> (default, description,
    range or None)."""
    path = config_dir() / file_name
    data = yaml.safe_load(path.read_text()) or {}
    comments = yaml_key_comments(path)
    result: dict[str, tuple[object, str, tuple | None]] = {}
    for section in ("/**", node_name, node_section(node_name)):
        params = (data.get(section) or {}).get("ros__parameters") or {}
        for name, value in params.items():
            description, value_range = description_and_range(comments.get(f"{section}.ros__parameters.{name}", name))
            result[name] = (value, description, value_range)
    return result
