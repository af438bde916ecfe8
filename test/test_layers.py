"""Package layering (docs/architecture.md, package layout): no lower layer imports a higher one.

core/ is pure algorithms and the world model (no rclpy, no ROS messages, nothing above it); ros/
is the shared rclpy shell and may use core/ but not the nodes or the launcher. Every import
statement counts, at module level or inside a function (a lazy import is still a dependency).
The imports are read with ``ast`` from the source files, nothing is imported.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "swarm_tracking"

#: layer -> packages of ours it must not import
FORBIDDEN = {
    "core": ("ros", "nodes", "launcher", "bag", "report"),
    "ros": ("nodes", "launcher"),
    # the tools sit beside the nodes, not above them: they share ros/ and core/
    "launcher": ("nodes",),
    "bag": ("nodes", "launcher", "report"),
    "report": ("nodes", "launcher"),
}
#: layer -> third-party top-level modules it must not import (core runs without ROS)
FORBIDDEN_EXTERNAL = {
    "core": ("rclpy", "rosbags", "mcap", "geometry_msgs", "sensor_msgs", "nav_msgs", "std_msgs", "builtin_interfaces"),
}


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, absolute dotted name) of every import in a module of the package."""
    module = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if path.name == "__init__.py":
        module = module.rsplit(".", 1)[0]
        package = module
    else:
        package = module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            # "from swarm_tracking import ros" imports the subpackage ros
            found += [(node.lineno, name)] + [(node.lineno, f"{name}.{alias.name}") for alias in node.names]
    return found


def violations(layer: str) -> list[str]:
    ours = [f"swarm_tracking.{name}" for name in FORBIDDEN.get(layer, ())]
    external = FORBIDDEN_EXTERNAL.get(layer, ())
    bad = []
    for path in sorted((PACKAGE / layer).rglob("*.py")):
        for line, name in imported_modules(path):
            hit_ours = any(name == o or name.startswith(o + ".") for o in ours)
            hit_external = name.split(".")[0] in external
            if hit_ours or hit_external:
                bad.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports {name}")
    return sorted(set(bad))


@pytest.mark.parametrize("layer", sorted(set(FORBIDDEN) | set(FORBIDDEN_EXTERNAL)))
def test_no_lower_layer_imports_a_higher_one(layer):
    assert violations(layer) == []


def test_the_import_reader_sees_absolute_relative_and_lazy_imports(tmp_path, monkeypatch):
    """The check itself can fail: a fake core module with each kind of forbidden import is caught."""
    fake = tmp_path / "swarm_tracking"
    (fake / "core" / "sub").mkdir(parents=True)
    (fake / "core" / "sub" / "__init__.py").write_text("")
    (fake / "core" / "sub" / "bad.py").write_text(
        "import numpy\n"
        "from swarm_tracking.core import geometry\n"
        "from swarm_tracking import ros\n"
        "from ...nodes import camera\n"
        "def lazy():\n"
        "    import rclpy\n"
        "    from swarm_tracking.report.metrics import wrap\n"
    )
    monkeypatch.setitem(globals(), "PACKAGE", fake)
    found = violations("core")
    assert found == [
        "swarm_tracking/core/sub/bad.py:3 imports swarm_tracking.ros",
        "swarm_tracking/core/sub/bad.py:4 imports swarm_tracking.nodes",
        "swarm_tracking/core/sub/bad.py:4 imports swarm_tracking.nodes.camera",
        "swarm_tracking/core/sub/bad.py:6 imports rclpy",
        "swarm_tracking/core/sub/bad.py:7 imports swarm_tracking.report.metrics",
        "swarm_tracking/core/sub/bad.py:7 imports swarm_tracking.report.metrics.wrap",
    ]
