"""Command line of scripts/bag.sh (no rclpy needed):

    python -m affine_nh_bag.cli info BAG [--json]
    python -m affine_nh_bag.cli repair BAG [--out DIR]
    python -m affine_nh_bag.cli analyze BAG [BAG_B] [--out DIR] [--scenario NAME] [--config FILE]

Exit codes: 0 ok, 2 the bag cannot be read or repaired (the message names the file and problem).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from affine_nh_bag.bagfile import BagError, BagReader, format_info, repair
from affine_nh_bag.gaps import GapFinder, format_gaps


def topic_spans(reader: BagReader, gaps: GapFinder | None = None) -> dict[str, tuple[int, int, int]]:
    """Per topic (first log time, last log time, count), by scanning the messages; gaps (by
    publish time, the header stamp where there is one) go into `gaps` when given."""
    spans: dict[str, list[int]] = {}
    for topic, log_time, publish_time, _ in reader.messages():
        if gaps is not None:
            gaps.add(topic, publish_time or log_time)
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
    gaps = GapFinder()
    spans = topic_spans(reader, gaps)
    info['gaps'] = gaps.as_list()
    first_stamp = min(gaps.first.values(), default=0)
    for t in info['topics']:
        first, last, count = spans.get(t['name'], (0, 0, 0))
        t['rate_hz'] = (count - 1) / ((last - first) * 1e-9) if count > 1 and last > first else 0.0
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(format_info(info))
        print(format_gaps(info['gaps'], first_stamp))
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


def cmd_analyze(args) -> int:
    from pathlib import Path
    from affine_nh_bag.analysis import analyze
    bags = [args.bag] + ([args.bag_b] if args.bag_b else [])
    out = Path(args.out) if args.out else Path(args.bag).resolve().parent / f'{Path(args.bag).resolve().name}_analysis'
    labels = args.labels.split(',') if args.labels else None
    result = analyze(bags, out, labels=labels, scenario=args.scenario, config_path=args.config,
                     log=lambda text: print(text, file=sys.stderr))
    for summary, bag in zip(result['summaries'], bags):
        print(f'[analyze] {bag}: {summary["samples"]} rows, |e1| {summary["e1_norm_initial"]} -> '
              f'{summary["e1_norm_final"]}, theta_hat_max {summary["theta_hat_max"]}', file=sys.stderr)
    print(f'[analyze] wrote into {out}:', file=sys.stderr)
    for path in result['paths'].values():
        print(f'  {path.name}', file=sys.stderr)
    print(out)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='bag.sh', description='Inspect and repair affine_nh / rosbag2 MCAP bags.')
    sub = p.add_subparsers(dest='command', required=True)
    pi = sub.add_parser('info', help='topics, types, counts, duration, rates, lost messages')
    pi.add_argument('bag', help='a bag directory (metadata.yaml + <name>_0.mcap) or a lone .mcap file')
    pi.add_argument('--json', action='store_true', help='machine-readable output')
    pr = sub.add_parser('repair', help='rewrite a killed/truncated recording into a complete bag')
    pr.add_argument('bag', help='the killed or truncated bag directory or .mcap file')
    pr.add_argument('--out', help='write the repaired bag to this new directory instead of in place')
    pa = sub.add_parser('analyze', help="paper figures, trajectory and summary.json of one bag or two (overlaid)")
    pa.add_argument('bag', help='a bag directory (metadata.yaml + <name>_0.mcap) or a lone .mcap file')
    pa.add_argument('bag_b', nargs='?', help='a second bag, overlaid on the figures (summary_2.json)')
    pa.add_argument('--out', help='output directory (default: <BAG>_analysis next to the bag)')
    pa.add_argument('--scenario', help='scenario name for summary.json and the model (default: from the bag, else paper)')
    pa.add_argument('--config', help='run configuration YAML (for the model drawn in the trajectory plot)')
    pa.add_argument('--labels', help='comma-separated legend labels for the runs')
    args = p.parse_args(argv)
    try:
        return {'info': cmd_info, 'repair': cmd_repair, 'analyze': cmd_analyze}[args.command](args)
    except BagError as exc:
        print(f'{_prog(args)}: error: {exc}', file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:  # ConfigError (bad --scenario/--config) is a ValueError
        print(f'{_prog(args)}: error: {type(exc).__name__}: {exc}', file=sys.stderr)
        return 2


def _prog(args) -> str:
    return 'analyze.sh' if args.command == 'analyze' else f'bag.sh {args.command}'


if __name__ == '__main__':
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C: a message, not a traceback (a bag is only read, or repaired into a new file)
        print('interrupted (SIGINT); outputs already written may be incomplete', file=sys.stderr)
        sys.exit(130)
