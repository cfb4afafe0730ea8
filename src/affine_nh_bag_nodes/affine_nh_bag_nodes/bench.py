"""Benchmark of the recorder (scripts/bench_bag.sh): throughput against a naive baseline, bag size.

    python -m affine_nh_bag_nodes.bench [--short] [--messages N]

1. Throughput, over real DDS between processes, for ConstrainedState messages of the boat's size:
   a publisher process sends N messages as fast as it can (reliable, history deep enough that
   nothing may be dropped), once to recorder_node and once to a baseline recorder process that
   works the naive way (typed subscription, so rclpy deserialises each message; then re-encodes
   it with mcap-ros2-support's CDR encoder and writes it, all in the DDS callback). Each side's
   throughput is N / (time of its last write - time of its first take); both must record all N.
2. Bag size per recorded second of the paper run: `run_sim.sh` (lock-step, recording) of the
   paper configuration (--short: 2 s of it), bag bytes / simulated seconds and / wall seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from affine_nh_core.commands import interrupted, raise_on_sigterm, require_count, signals_held

TOPIC = '/bench/state'
REPO = Path(__file__).resolve().parents[3]


def _state_message(k: int):
    from affine_nh_msgs.msg import ConstrainedState
    msg = ConstrainedState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    msg.header.frame_id = 'world'
    msg.system = 'boat_on_river'
    msg.q = [0.001 * k, 0.5, 0.25]
    msg.q_dot = [1.0, 0.1, 0.01]
    msg.z = [0.002 * k, 0.25]
    msg.z_dot = [1.0, 0.01]
    msg.multiplier = [0.1]
    msg.constraint_residual = [0.0]
    return msg


def _qos(depth: int):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def run_publisher(n: int) -> None:
    """Publish n messages as fast as possible once a subscriber matched; report and linger."""
    import rclpy
    from rclpy.node import Node
    rclpy.init()
    node = Node('bench_publisher')
    pub = node.create_publisher(type(_state_message(0)), TOPIC, _qos(n))
    messages = [_state_message(k) for k in range(n)]
    while pub.get_subscription_count() < 1:
        time.sleep(0.01)
    time.sleep(0.5)
    t0 = time.perf_counter()
    for msg in messages:
        pub.publish(msg)
    elapsed = time.perf_counter() - t0
    print(f'published {n} in {elapsed:.4f} s', flush=True)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    while not stop:
        time.sleep(0.1)
    node.destroy_node()
    rclpy.try_shutdown()


def run_baseline_recorder(output: str, n: int) -> None:
    """The naive recorder: deserialise (typed subscription), re-encode with mcap_ros2, write, in the callback."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from mcap_ros2._dynamic import serialize_dynamic

    from affine_nh_bag import definitions
    from affine_nh_bag.bagfile import BagWriter

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node('bench_baseline_recorder')
    type_name = 'affine_nh_msgs/msg/ConstrainedState'
    encode = serialize_dynamic(type_name, definitions.full_definition(type_name))[type_name]
    writer = BagWriter(output)
    channel = writer.add_topic(TOPIC, type_name)
    timing = {'first': None, 'last': None, 'count': 0}

    def to_dict(msg):
        return {'header': {'stamp': {'sec': msg.header.stamp.sec, 'nanosec': msg.header.stamp.nanosec},
                           'frame_id': msg.header.frame_id},
                'system': msg.system, 'q': list(msg.q), 'q_dot': list(msg.q_dot), 'z': list(msg.z),
                'z_dot': list(msg.z_dot), 'multiplier': list(msg.multiplier),
                'constraint_residual': list(msg.constraint_residual),
                'multiplier_is_estimate': msg.multiplier_is_estimate}

    def on_message(msg):
        now = time.time_ns()
        if timing['first'] is None:
            timing['first'] = now
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        writer.write(channel, encode(to_dict(msg)), now, stamp)
        timing['count'] += 1
        timing['last'] = time.time_ns()
        if timing['count'] == n:
            print(f'baseline wrote {n}', flush=True)

    node.create_subscription(type(_state_message(0)), TOPIC, on_message, _qos(n))
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    print('baseline ready', flush=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not stop:
        executor.spin_once(timeout_sec=0.1)
    writer.close({'affine_nh.first_take_ns': str(timing['first'] or 0),
                  'affine_nh.last_write_ns': str(timing['last'] or 0)})
    node.destroy_node()
    rclpy.try_shutdown()


def _wait_for(proc, log: Path, pattern: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pattern in log.read_text(errors='replace'):
            return
        if proc.poll() is not None:
            raise RuntimeError(f'{log.name}: exited {proc.returncode}:\n{log.read_text()[-3000:]}')
        time.sleep(0.05)
    raise RuntimeError(f'{log.name}: no "{pattern}" within {timeout} s:\n{log.read_text()[-3000:]}')


def _start(argv, log: Path, started: list):
    """A process in its own session, output to log; appended to `started` (whose finally stops it)."""
    started.append(subprocess.Popen(argv, stdout=open(log, 'wb'), stderr=subprocess.STDOUT, start_new_session=True))
    return started[-1]


def _children() -> dict[int, int]:
    """{pid: process group} of this process's children, running or not yet reaped."""
    me, found = str(os.getpid()), {}
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()   # state, ppid, pgrp, ...
        except OSError:
            continue
        if fields[1] == me:
            found[int(stat.parent.name)] = int(fields[2])
    return found


def _signal_child(pid: int, pgrp: int, sig: int) -> None:
    """`sig` to the child's group if it leads one (its session), else (before its setsid) to it alone."""
    try:
        os.killpg(pgrp, sig) if pgrp == pid else os.kill(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _end_children(grace: float = 10.0) -> None:
    """SIGTERM to every child still there, SIGKILL to those alive after `grace` s, and each one reaped, so
    that nothing the benchmark started outlives it: one whose Popen a signal lost (inside subprocess.Popen,
    after the fork), or one left by a stop that a signal cut short."""
    children = _children()
    for pid, pgrp in children.items():
        _signal_child(pid, pgrp, signal.SIGTERM)
    deadline = time.monotonic() + grace
    while True:
        children = {pid: g for pid, g in children.items() if not _reaped(pid)}
        if not children or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    for pid, pgrp in children.items():
        _signal_child(pid, pgrp, signal.SIGKILL)
        _reaped(pid, block=True)


def _reaped(pid: int, block: bool = False) -> bool:
    """Reap the child pid if it has exited (block: wait until it has); True when it is gone."""
    try:
        return os.waitpid(pid, 0 if block else os.WNOHANG)[0] == pid
    except ChildProcessError:      # reaped already (by its Popen)
        return True


def _stop(proc, sig: int = signal.SIGINT) -> None:
    """`sig` to the process's group, SIGKILL after 30 s."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        except ProcessLookupError:
            proc.wait()


def measure(kind: str, n: int, work: Path) -> dict:
    """One recorder (ours or the baseline) against a fresh publisher; returns its figures."""
    from ament_index_python.packages import get_package_prefix
    from affine_nh_bag.bagfile import BagReader

    bag = work / f'{kind}_bag'
    rec_log, pub_log = work / f'{kind}_recorder.log', work / f'{kind}_publisher.log'
    started = []   # stopped in the finally, a signal included (each process is in it from its start)
    try:
        if kind == 'ours':
            exe = Path(get_package_prefix('affine_nh_bag_nodes')) / 'lib' / 'affine_nh_bag_nodes' / 'recorder_node'
            rec = _start([str(exe), '--ros-args', '-p', f'output:={bag}', '-p', f"topics:=['{TOPIC}']",
                          '-p', f'qos_depth:={n}', '-p', 'status_period:=0.2'], rec_log, started)
            _wait_for(rec, rec_log, 'recording to', 60)
        else:
            rec = _start([sys.executable, '-m', 'affine_nh_bag_nodes.bench', '--baseline-recorder', str(bag), str(n)],
                         rec_log, started)
            _wait_for(rec, rec_log, 'baseline ready', 60)
        pub = _start([sys.executable, '-m', 'affine_nh_bag_nodes.bench', '--publish', str(n)], pub_log, started)
        _wait_for(pub, pub_log, 'published', 600)
        if kind == 'ours':
            deadline = time.monotonic() + 600
            while time.monotonic() < deadline:  # the writer thread drains the queue after the last take
                out = rec_log.read_text(errors='replace')
                if f'subscribed to {TOPIC}' in out:
                    break
                time.sleep(0.1)
            time.sleep(0.5)
            _settle(bag, rec, rec_log, n)
        else:
            _wait_for(rec, rec_log, f'baseline wrote {n}', 600)
    finally:
        with signals_held():   # a signal during these waits must not leave the rest running
            for proc in started:
                _stop(proc)
    reader = BagReader(bag)
    custom = reader.custom_data
    count = reader.topics[TOPIC].message_count
    lost = json.loads(custom.get('affine_nh.lost', '{}')).get(TOPIC, 0)
    span = (int(custom['affine_nh.last_write_ns']) - int(custom['affine_nh.first_take_ns'])) * 1e-9
    payload = sum(len(data) for _, _, _, data in reader.messages())
    publish_s = float(pub_log.read_text().split(' in ')[1].split()[0])
    return {'recorder': kind, 'published': n, 'recorded': count, 'lost': lost, 'seconds': span,
            'msgs_per_s': count / span if span > 0 else float('nan'),
            'MB_per_s': payload / span / 1e6 if span > 0 else float('nan'),
            'message_bytes': payload / max(count, 1), 'publisher_msgs_per_s': n / publish_s}


def _settle(bag: Path, rec, log: Path, n: int) -> None:
    """Wait until recorder_node's status says it wrote n messages (it publishes status every 0.2 s)."""
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from affine_nh_msgs.msg import RecorderStatus
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # rclpy's would shut the context down under it
    node = Node('bench_watch')
    written = [0]

    def on_status(msg):
        if TOPIC in msg.topics:
            written[0] = msg.written[list(msg.topics).index(TOPIC)]
    node.create_subscription(RecorderStatus, '/affine_nh/recorder_status', on_status, 10)
    deadline = time.monotonic() + 600
    try:
        while written[0] < n and time.monotonic() < deadline and rec.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def bag_size_of_paper_run(short: bool, work: Path) -> dict:
    out = work / 'paper_run'
    argv = [str(REPO / 'scripts' / 'run_sim.sh'), '--out', str(out)]
    if short:
        argv += ['--duration', '2']
    t0 = time.monotonic()
    with subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          start_new_session=True) as proc:
        try:
            stdout, stderr = proc.communicate()
        finally:   # a signal: SIGTERM lets run_sim.sh stop its nodes and finish the bag
            with signals_held():
                _stop(proc, signal.SIGTERM)
    result = subprocess.CompletedProcess(argv, proc.returncode, stdout, stderr)
    wall = time.monotonic() - t0
    if result.returncode != 0:
        raise RuntimeError(f'run_sim.sh failed ({result.returncode}):\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}')
    from affine_nh_bag.bagfile import BagReader
    reader = BagReader(out / 'bag')
    info = reader.info()
    size = sum(p.stat().st_size for p in (out / 'bag').iterdir())
    simulated = 2.0 if short else json.loads((out / 'summary.json').read_text())['duration_s']
    return {'simulated_s': simulated, 'recorded_wall_s': info['duration_s'], 'bag_bytes': size,
            'messages': info['message_count'], 'lost': info['lost_total'],
            'bytes_per_simulated_s': size / simulated, 'bytes_per_recorded_wall_s': size / info['duration_s'],
            'run_sim_wall_s': wall}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='bench_bag.sh')
    p.add_argument('--short', action='store_true', help='smoke test: few messages, a 2 s paper run')
    p.add_argument('--messages', type=int, help='messages per throughput trial (default 20000; short 2000)')
    p.add_argument('--work', help='directory for the bags and logs (default: a new temporary directory)')
    p.add_argument('--publish', type=int, help=argparse.SUPPRESS)
    p.add_argument('--baseline-recorder', nargs=2, metavar=('BAG', 'N'), help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    require_count(p, '--publish', a.publish)
    if a.publish is not None:        # the benchmark's own helper processes
        run_publisher(a.publish)
        return 0
    if a.baseline_recorder:
        run_baseline_recorder(a.baseline_recorder[0], int(a.baseline_recorder[1]))
        return 0
    require_count(p, '--messages', a.messages)
    n = a.messages if a.messages is not None else (2000 if a.short else 20000)
    try:
        work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix='affine_nh_bench_bag_'))
        work.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        p.error(f'--work {a.work}: cannot create the directory ({exc.strerror})')
    raise_on_sigterm()
    try:
        try:
            return _benchmark(a.short, n, work)
        finally:
            with signals_held():
                _end_children()
    except KeyboardInterrupt as exc:   # Ctrl-C or SIGTERM: the finally blocks have stopped every process started
        return interrupted('bench_bag', exc, f'nothing measured is reported, logs in {work}')
    except RuntimeError as exc:        # a process of the benchmark failed: its log tail is in the message
        print(f'bench_bag: failed: {exc}', file=sys.stderr)
        return 1


def _benchmark(short: bool, n: int, work: Path) -> int:
    """Both throughput trials, then the bag size of the paper run, printed as they come."""
    print(f'[bench_bag] {n} ConstrainedState messages per trial, ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID")}, '
          f'work dir {work}', flush=True)
    results = [measure('ours', n, work), measure('baseline', n, work)]
    for r in results:
        print(f'[bench_bag] {r["recorder"]:>8}: {r["recorded"]}/{r["published"]} recorded, lost {r["lost"]}, '
              f'{r["msgs_per_s"]:,.0f} msgs/s, {r["MB_per_s"]:.2f} MB/s ({r["message_bytes"]:.0f} B/msg; '
              f'publisher sent {r["publisher_msgs_per_s"]:,.0f} msgs/s)')
    ours, base = results
    ratio = ours['msgs_per_s'] / base['msgs_per_s']
    drops_ok = all(r['recorded'] == r['published'] and r['lost'] == 0 for r in results)
    print(f'[bench_bag] ratio recorder_node / baseline = {ratio:.2f}x (target >= 5x); zero drops: '
          f'{"yes" if drops_ok else "NO"}')
    if ours['msgs_per_s'] > 0.8 * ours['publisher_msgs_per_s']:
        print('[bench_bag] note: recorder_node kept up with the publisher; its throughput (and the ratio) '
              'is a lower bound')
    size = bag_size_of_paper_run(short, work)
    print(f'[bench_bag] paper run ({size["simulated_s"]:g} s simulated, lock-step, {size["recorded_wall_s"]:.1f} s '
          f'recorded): bag {size["bag_bytes"] / 1024:.1f} KiB, {size["messages"]} messages, lost {size["lost"]}: '
          f'{size["bytes_per_simulated_s"] / 1024:.1f} KiB per simulated s, '
          f'{size["bytes_per_recorded_wall_s"] / 1024:.1f} KiB per recorded (wall) s')
    (work / 'bench_bag.json').write_text(json.dumps({'throughput': results, 'ratio': ratio, 'bag_size': size},
                                                    indent=2))
    print(f'[bench_bag] figures in {work / "bench_bag.json"}')
    return 0 if drops_ok and size['lost'] == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
