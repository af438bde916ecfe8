"""Entry points for executables whose node a later version provides (DESIGN.md §1 lists them
all from the start so that `ros2 run` and the launcher see a stable set of names)."""

import sys


def _not_implemented(name: str) -> int:
    print(f"swarm_tracking: '{name}' is not implemented in this version", file=sys.stderr)
    return 2


def _entry(name: str):
    def main() -> int:
        return _not_implemented(name)

    main.__name__ = name
    return main


swarm_launch = _entry("swarm_launch")
swarm_record = _entry("swarm_record")
swarm_replay = _entry("swarm_replay")
swarm_report = _entry("swarm_report")
