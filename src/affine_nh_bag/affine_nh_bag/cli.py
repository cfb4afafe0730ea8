"""Command line of scripts/bag.sh (no rclpy needed):

    python -m affine_nh_bag.cli info BAG [--json]
    python -m affine_nh_bag.cli repair BAG [--out DIR]
    python -m affine_nh_bag.cli analyze BAG [BAG_B] [--out DIR] [--scenario NAME] [--config FILE]

Exit codes: 0 ok, 2 the bag cannot be read or repaired, or is being recorded now (the message names the
file and problem), 1 the repaired bag cannot be written (a full disk; the original is untouched), 141
stdout closed by its reader (`bag.sh info BAG | head -1`): silent, the work done, as a Unix tool killed by SIGPIPE.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from dataclasses import dataclass
from typing import Sequence

from affine_nh_bag import definitions
from affine_nh_bag.bagfile import BagError, BagReader, _bag_mcaps, format_info, refuse_if_live
from affine_nh_bag.gaps import GapFinder, format_gaps, run_origin_ns
from affine_nh_bag.repair import Scan, damage_message, repair, scan_mcap


@dataclass
class _Span:
    first: int = 0                      # log times, ns
    last: int = 0
    count: int = 0
    first_msg: tuple | None = None      # (channel, schema, data) of the first and last message
    last_msg: tuple | None = None
    earliest_stamp: int | None = None   # the smallest publish time (header stamp), ns


def topic_spans(reader: BagReader, gaps: GapFinder | None = None) -> tuple[dict[str, _Span], Scan]:
    """Per topic first/last log time and count, by reading every chunk (a damaged one is skipped and
    listed in the Scan); gaps (by publish time, the header stamp where there is one) go into `gaps`."""
    spans: dict[str, _Span] = {}

    def on_message(channel, schema, message) -> None:
        if channel is None:
            return
        stamp = message.publish_time or message.log_time
        if gaps is not None:
            gaps.add(channel.topic, stamp)
        s = spans.get(channel.topic)
        if s is None:
            s = spans[channel.topic] = _Span(message.log_time, message.log_time, 0)
            s.first_msg = s.last_msg = (channel, schema, message.data)
        s.count += 1
        s.earliest_stamp = stamp if s.earliest_stamp is None else min(s.earliest_stamp, stamp)
        if message.log_time < s.first:
            s.first, s.first_msg = message.log_time, (channel, schema, message.data)
        if message.log_time >= s.last:
            s.last, s.last_msg = message.log_time, (channel, schema, message.data)

    return spans, scan_mcap(reader.mcap_path, on_message)


def simulated_span(reader: BagReader, spans: dict[str, _Span]) -> tuple[str, float] | None:
    """(source, seconds) of simulated time: /clock's first and last value, else the header stamps of the
    stamped topic with the most messages; None when the bag has neither."""
    def stamp_s(msg) -> float:
        decoded = reader._decoder(msg[0], msg[1])(msg[2])
        stamp = decoded.clock if hasattr(decoded, 'clock') else decoded.header.stamp
        return stamp.sec + 1e-9 * stamp.nanosec
    candidates = [t for t in spans if reader.topics[t].type == 'rosgraph_msgs/msg/Clock']
    candidates += sorted((t for t in spans if t not in candidates and definitions.starts_with_stamp(reader.topics[t].type)),
                         key=lambda t: -spans[t].count)
    for topic in candidates:
        try:
            return f'{topic} stamps' if 'Clock' not in reader.topics[topic].type else topic, \
                stamp_s(spans[topic].last_msg) - stamp_s(spans[topic].first_msg)
        except Exception:  # noqa: BLE001 - a message without a readable stamp: try the next topic
            continue
    return None


def cmd_info(args) -> int:
    reader = BagReader(args.bag)
    info = reader.info()
    gaps = GapFinder()
    spans, scan = topic_spans(reader, gaps)
    info['gaps'] = gaps.as_list()
    sim = simulated_span(reader, spans)
    info['simulated_s'], info['simulated_from'] = (sim[1], sim[0]) if sim else (None, None)
    for t in info['topics']:
        s = spans.get(t['name'], _Span())
        t['rate_hz'] = (s.count - 1) / ((s.last - s.first) * 1e-9) if s.count > 1 and s.last > s.first else 0.0
        t['rate_per_simulated_s'] = ((s.count - 1) / sim[1] if sim and sim[1] > 0 and s.count > 1 else None)
    info['damaged_chunks'] = [d.describe(reader.start_ns) for d in scan.dropped]
    info['damaged_indexes'] = scan.index_damage
    info['data_ends'] = None if scan.damaged else _data_ends(args.bag, reader)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(format_info(info))
        print(format_gaps(info['gaps'], *_gap_origin(reader, spans, gaps)))
        if info['data_ends']:
            print(f"Incomplete:   {info['data_ends']} (scripts/analyze.sh says the same; its summary.json has "
                  '"complete": false)')
    if scan.damaged:
        raise BagError(damage_message(reader, args.bag, scan))
    return 0


def _gap_origin(reader: BagReader, spans: dict[str, _Span], gaps: GapFinder) -> tuple[int, str]:
    """(t = 0 in ns, what it is) for the Gaps block: a run's bag, the analysis' t = 0 (run_sim.sh's and
    summary.json's times); a bag without a state topic, its first stamp."""
    from affine_nh_bag.analysis import STATE, pick_topic
    state = pick_topic(reader, STATE)
    if state in spans and spans[state].earliest_stamp is not None:
        origin = run_origin_ns(spans[state].earliest_stamp)
        return origin, ("the run's first state, as in analyze.sh and run_sim.sh" if origin else
                        'simulated t = 0, as in analyze.sh and run_sim.sh')
    return min(gaps.first.values(), default=0), 'the first stamp'


def _data_ends(bag, reader) -> str | None:
    """'data ends at t = a s of the b s run' for a run_sim.sh bag whose rows end before its requested
    duration (the analysis' rule), else None; only for bags that carry the duration (affine_nh.run_duration_s)."""
    if not {'affine_nh.run_duration_s', 'affine_nh.run'} & set(reader.custom_data):
        return None
    from affine_nh_bag.analysis import read_rows
    try:
        ends = read_rows(bag).ends_early
    except (BagError, ValueError, KeyError):   # not a suite bag (no state topic...): info shows the rest
        return None
    return (f"data ends at t = {ends['data_ends_s']:.3f} s of the {ends['run_duration_s']:g} s run"
            if ends else None)


def cmd_repair(args) -> int:
    result = repair(args.bag, args.out)
    if result.leftover is not None:
        print(f'removed {result.leftover}, left by an earlier repair that did not finish')
    if result.metadata_from:
        print(f'repaired {result.bag}: metadata.yaml rewritten from the complete {result.metadata_from} '
              f'({result.messages} messages from {result.chunks} chunks, every one intact: nothing dropped; '
              'the .mcap is untouched and the bag stays complete)')
        for kept in result.kept:
            print(f'the wrong metadata.yaml is kept as {kept}')
        return 0
    print(f'repaired {result.bag}: recovered {result.messages} messages from {result.chunks} '
          f'complete chunks')
    for topic, count in sorted(result.topics.items()):
        print(f'  {topic}: {count}')
    for dropped in result.dropped:
        print(f'dropped {dropped.describe(result.start_ns)}')
    for problem in result.index_damage:
        print(f'rewrote {problem.split(" (", 1)[0].removeprefix("the ")}')
    for kept in result.kept:
        print(f'the damaged original is kept as {kept}')
    if result.error:
        print(f'reading stopped at the damage: {result.error}')
    return 0


def _another_runs_files(out, bags) -> str:
    """The data of a run other than the analysed bags that `out` holds (its bag, a simulate.sh run's
    timeseries, a study's results), comma-separated; '' when `out` holds no run, or every bag given is its
    own bag (in any spelling: the directory or its .mcap), so an earlier analysis' figures may be redone."""
    from pathlib import Path
    out = Path(out)
    own = (out / 'bag').resolve()
    if all(own in (Path(b).resolve(), Path(b).resolve().parent) for b in bags):
        return ''
    return ', '.join(name for name in ('bag', 'timeseries.npz', 'robustness.json') if (out / name).exists())


def cmd_analyze(args) -> int:
    from pathlib import Path
    from affine_nh_bag.analysis import analyze
    bags = [args.bag] + ([args.bag_b] if args.bag_b else [])
    for bag in map(Path, bags):   # before the output directory is made: a refusal leaves nothing behind
        if bag.exists():
            refuse_if_live(bag, _bag_mcaps(bag))
    out = Path(args.out) if args.out else Path(args.bag).resolve().parent / f'{Path(args.bag).resolve().name}_analysis'
    labels = args.labels.split(',') if args.labels else None
    if args.config:  # the shared check of an input file, before any bag is read or directory made
        from affine_nh_core.inputs import check_input_file
        check_input_file(args.config, '--config')
    if args.scenario:
        from affine_nh_core.config import SCENARIOS
        if args.scenario not in SCENARIOS:
            raise BagError(f'--scenario: unknown scenario {args.scenario!r} (known: {", ".join(SCENARIOS)})')
    if labels is not None and len(labels) != len(bags):
        raise BagError(f'--labels: {len(labels)} labels for {len(bags)} bag{"s" if len(bags) > 1 else ""} '
                       f'({args.labels!r}); give one label per bag')
    held = _another_runs_files(out, bags)
    if held:   # also its own bag beside another: summary.json or summary_2.json of another run in it
        raise BagError(f'--out {out} holds another run ({held}): its figures and summary.json would be replaced by '
                       f'those of {" and ".join(bags)}, beside its own data; choose another --out (the default is '
                       'BAG_analysis beside the bag)')
    from affine_nh_core.outputs import OutDirBusy, lock_out_dir
    try:  # one run per directory (the lock of run_sim.sh and simulate.sh), held until the analysis is written
        lock = lock_out_dir(out, _analyze_prog())
    except OutDirBusy as exc:
        raise BagError(str(exc)) from None
    with lock if lock is not None else contextlib.nullcontext():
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
    pa = sub.add_parser('analyze', prog=_analyze_prog(),
                        help="paper figures, trajectory and summary.json of one bag or two (overlaid)")
    pa.add_argument('bag', help='a bag directory (metadata.yaml + <name>_0.mcap) or a lone .mcap file')
    pa.add_argument('bag_b', nargs='?', help='a second bag, overlaid on the figures (summary_2.json)')
    pa.add_argument('--out', help='output directory (default: <BAG>_analysis next to the bag)')
    pa.add_argument('--scenario', help='scenario name for summary.json and the model (default: from the bag, else paper)')
    pa.add_argument('--config', help='run configuration YAML (for the model drawn in the trajectory plot)')
    pa.add_argument('--labels', help='comma-separated legend labels for the runs')
    args = p.parse_args(argv)
    from affine_nh_core.errors import ConfigError
    from affine_nh_core.outputs import WriteError
    try:
        return {'info': cmd_info, 'repair': cmd_repair, 'analyze': cmd_analyze}[args.command](args)
    except WriteError as exc:  # disk full writing a figure or summary: a failure, the partial file removed
        print(f'{_prog(args)}: error: {exc}', file=sys.stderr)
        return 1
    except BagError as exc:   # exit_code 1: a failure (e.g. a full disk), not bad input
        print(f'{_prog(args)}: error: {exc}', file=sys.stderr)
        return getattr(exc, 'exit_code', 2)
    except ConfigError as exc:   # bad --scenario/--config: the key and the problem, no class name
        print(f'{_prog(args)}: error: {exc}', file=sys.stderr)
        return 2
    except BrokenPipeError:  # stdout closed by its reader: not bad input (handled in __main__)
        raise
    except (ValueError, OSError) as exc:  # ConfigError (bad --scenario/--config) is a ValueError
        print(f'{_prog(args)}: error: {type(exc).__name__}: {exc}', file=sys.stderr)
        return 2


def _prog(args) -> str:
    return _analyze_prog() if args.command == 'analyze' else f'bag.sh {args.command}'


def _analyze_prog() -> str:
    """The command the user typed: analyze.sh sets AFFINE_NH_PROG (as lifecycle.sh does), else bag.sh analyze."""
    return os.environ.get('AFFINE_NH_PROG', 'bag.sh analyze')


if __name__ == '__main__':
    from affine_nh_core.errors import closed_stdout_exit
    try:
        code = main()
        sys.stdout.flush()  # a closed stdout raises here, not in the flush at exit
        sys.exit(code)
    except BrokenPipeError:
        sys.exit(closed_stdout_exit())
    except KeyboardInterrupt:  # Ctrl-C: a message, not a traceback (a bag is only read, or repaired into a new file)
        print('interrupted (SIGINT); outputs already written may be incomplete', file=sys.stderr)
        sys.exit(130)
