"""swarm_bag: describe or recover a bag (docs/architecture.md §5).

    swarm_bag info DIR [--json]          topics, types, counts, duration, compression, files
    swarm_bag recover DIR [--output NEW] make a bag whose writer was killed complete

Both take a bag directory (ours or one rosbag2 wrote, split bags included) or a bare .mcap file.
``info`` reads crashed bags too (counts come from the records, not from a summary) and says
which files are unfinished. ``recover`` streams each unfinished file as ``mcap recover`` does and
rewrites it in place (or into ``--output``), then writes metadata.yaml anew.

Exit status: 0 done; 2 no bag at the path or bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys

from swarm_tracking.bag.reader import BagError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm_bag", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="topics, types, message counts, duration, compression and files of a bag")
    p_info.add_argument("bag", help="bag directory or .mcap file")
    p_info.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p_rec = sub.add_parser("recover", help="rewrite a bag whose writer was killed into a complete one")
    p_rec.add_argument("bag", help="bag directory or .mcap file")
    p_rec.add_argument("--output", help="write the recovered bag into this directory instead of in place")
    return parser


def main(argv: list[str] | None = None) -> int:
    options = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    from swarm_tracking.bag.recover import format_info, info, recover, unfinished

    try:
        if options.command == "info":
            data = info(options.bag)
            print(json.dumps(data, indent=2) if options.json else format_info(data))
            return 0
        reasons = unfinished(options.bag)
        out = recover(options.bag, options.output)
        if reasons or options.output:
            data = info(out)
            print(
                f"swarm_bag: recovered {out}: {data['messages']} messages in {len(data['files'])} file(s)"
                + (f" ({'; '.join(reasons)})" if reasons else "")
            )
        else:
            print(f"swarm_bag: {out} is complete; nothing to recover")
        return 0
    except (BagError, NotADirectoryError, PermissionError) as err:
        print(f"swarm_bag: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
