"""Command line of scripts/bag.sh (no rclpy needed):

    python -m affine_nh_bag.cli info BAG [--json]
    python -m affine_nh_bag.cli repair BAG [--out DIR]

Exit codes: 0 ok, 2 the bag cannot be read or repaired (the message names the file and problem).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from affine_nh_bag.bagfile import BagError, BagReader, format_info, repair


def topic_spans(reader: BagReader) -> dict[str, tuple[int, int, int]]:
    """Per topic (first log time, last log time, count), by scanning the messages."""
    spans: dict[str, list[int]] = {}
    for topic, log_time, _, _ in reader.messages():
        s = spans.get(topic)
        if s is None:
            spans[topic] = [log_time, log_time, 1]
        else:
            s[1] = log_time
            s[2] += 1
    return {k: tuple(v) for k, v in spans.items()}


def cmd_info(args) -> int:
    reader = BagReader(args.bag)
    info = reader.info()
    spans = topic_spans(reader)
    for t in info['topics']:
        first, last, count = spans.get(t['name'], (0, 0, 0))
        t['rate_hz'] = (count - 1) / ((last - first) * 1e-9) if count > 1 and last > first else 0.0
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(format_info(info))
    return 0


def cmd_repair(args) -> int:
    result = repair(args.bag, args.out)
    print(f'repaired {result.bag}: recovered {result.messages} messages from {result.chunks} '
          f'complete chunks')
    for topic, count in sorted(result.topics.items()):
        print(f'  {topic}: {count}')
    if result.original is not None:
        print(f'the damaged file is kept as {result.original}')
    if result.error:
        print(f'reading stopped at the damage: {result.error}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='bag.sh', description='Inspect and repair affine_nh / rosbag2 MCAP bags.')
    sub = p.add_subparsers(dest='command', required=True)
    pi = sub.add_parser('info', help='topics, types, counts, duration, rates, lost messages')
    pi.add_argument('bag')
    pi.add_argument('--json', action='store_true', help='machine-readable output')
    pr = sub.add_parser('repair', help='rewrite a killed/truncated recording into a complete bag')
    pr.add_argument('bag')
    pr.add_argument('--out', help='write the repaired bag to this new directory instead of in place')
    args = p.parse_args(argv)
    try:
        return {'info': cmd_info, 'repair': cmd_repair}[args.command](args)
    except BagError as exc:
        print(f'bag.sh {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
