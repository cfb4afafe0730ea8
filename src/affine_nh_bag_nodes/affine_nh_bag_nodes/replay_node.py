"""replay_node: publish a bag's messages again, with their recorded timing and QoS.

Parameters: bag (path), rate (playback speed factor, default 1.0), topics (subset; default all),
loop (bool), clock (bool: publish rosgraph_msgs/Clock with the bag's time at clock_rate Hz; a
recorded /clock topic is then not replayed), clock_rate (Hz), start_delay (s to wait for
subscribers to match before the first message).

Messages go out as the recorded CDR bytes (publish_raw), so what a subscriber receives is
bit-for-bit what was recorded. Message i is published at wall time start + (log_time_i -
log_time_0) / rate. ``python -m affine_nh_bag_nodes.replay_node --controller BAG`` is the lock-step
controller regression check of ``scripts/replay.sh --controller`` (see replay_controller()).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from affine_nh_bag.bagfile import BagError, BagReader
from affine_nh_bag_nodes.recorder_node import _import_type
from affine_nh_bag.repair import require_intact
from affine_nh_bag_nodes.ros_qos import dict_to_profile

def _declare(node: Node, name: str, default):
    """A parameter that accepts 2 as well as 2.0 (dynamic typing), so `-p rate:=2` works."""
    from rcl_interfaces.msg import ParameterDescriptor
    return node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))



#: the slowest replay rate
MIN_RATE = 1e-6


def _number(value, name: str) -> float:
    """A parameter that must be a number (replay.sh passes --rate as text): BagError naming it otherwise."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise BagError(f'parameter {name}: must be a number, got {value!r}') from None


class ReplayNode(Node):
    """Timed playback of a bag's topics."""
    #: the longest single sleep between messages: a stop signal is acted on within it
    STOP_POLL_S = 0.05

    def __init__(self, node_name: str = 'replay', **kwargs: object) -> None:
        super().__init__(node_name, **kwargs)   # kwargs: rclpy Node's (namespace, parameter_overrides, ...)
        self.bag_path = _declare(self, 'bag', '').value
        self.rate = _number(_declare(self, 'rate', 1.0).value, 'rate')
        topics = [t for t in (_declare(self, 'topics', ['']).value or []) if t]
        self.loop = bool(_declare(self, 'loop', False).value)
        self.clock = bool(_declare(self, 'clock', False).value)
        self.clock_rate = float(_declare(self, 'clock_rate', 100.0).value)
        self.start_delay = float(_declare(self, 'start_delay', 1.0).value)
        if not self.bag_path:
            raise BagError('parameter bag: no bag given (-p bag:=PATH)')
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise BagError(f'parameter rate: must be a finite number > 0, got {self.rate}')
        if self.rate < MIN_RATE:   # a wait of recorded time / rate beyond the platform's time_t: OverflowError
            raise BagError(f'parameter rate: must be at least {MIN_RATE:g} (a million times slower), got {self.rate:g}')
        self.reader = BagReader(self.bag_path)
        require_intact(self.reader, self.bag_path)   # a damaged chunk: bag.sh info's message, not a ZstdError
        unknown = [t for t in topics if t not in self.reader.topics]
        if unknown:
            raise BagError(f'{self.bag_path}: no topic {", ".join(unknown)} in the bag '
                           f'(it has {", ".join(sorted(self.reader.topics))})')
        self.topics = topics or sorted(self.reader.topics)
        if self.clock and '/clock' in self.topics:
            self.topics.remove('/clock')
        self.publishers_ = {}
        for name in self.topics:
            info = self.reader.topics[name]
            try:
                msg_type = _import_type(info.type)
            except (ImportError, AttributeError, ValueError) as exc:
                raise BagError(f'{self.bag_path}: topic {name}: type {info.type} is not installed ({exc})') from exc
            self.publishers_[name] = self.create_publisher(msg_type, name, dict_to_profile(info.qos_profiles))
        if self.clock:
            from rosgraph_msgs.msg import Clock
            self._clock_type = Clock
            self.clock_pub = self.create_publisher(Clock, '/clock', 10)
        self.published = 0
        self.passes = 0          # passes through the bag begun (--loop: more than one)
        self.at_ns = None        # log time of the last message published
        self.finished = False    # the last pass reached the bag's end (not stopped by a signal)
        # set by the signal handler: a plain flag, as an Event's set() there can deadlock on the lock its
        # wait() holds in the same (main) thread
        self.stop_requested = False

    def _publish_clock(self, bag_ns: int) -> None:
        msg = self._clock_type()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_ns), 1_000_000_000)
        self.clock_pub.publish(msg)

    def _warn_of_other_publishers(self) -> None:
        """Another publisher on a replayed topic (a second replay, a live run on this domain): its listeners
        would get both streams, mixed; say so once (the run's graph guard fails a run for it)."""
        for topic in self.topics:
            infos = self.get_publishers_info_by_topic(topic)   # this replay's own publisher is one of them
            if len(infos) > 1:   # (by count: a second replay has the same node name)
                others = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos})
                self.get_logger().warning(
                    f'{len(infos)} publishers on {topic}, this replay and another (nodes {", ".join(others)}; '
                    f'ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}): its listeners get both streams, mixed; '
                    'stop the other or replay on another domain')
                return

    def play(self) -> int:
        """Play once (or loop until stopped); returns the number of messages published."""
        self.get_logger().info(f'replaying {self.reader.path}: {len(self.topics)} topics at rate {self.rate:g}'
                               + (', looping' if self.loop else '') + (', publishing /clock' if self.clock else ''))
        time.sleep(self.start_delay)
        self._warn_of_other_publishers()
        while not self.stop_requested:
            self.passes += 1
            first = None
            start = time.monotonic()
            next_clock = 0.0
            for topic, log_time, _, data in self.reader.messages(topics=self.topics):
                if self.stop_requested:
                    break
                if first is None:
                    first = log_time
                offset = (log_time - first) * 1e-9 / self.rate
                while True:
                    now = time.monotonic() - start
                    if self.clock and now >= next_clock:
                        self._publish_clock(first + int(now * self.rate * 1e9))
                        next_clock += 1.0 / self.clock_rate
                    wait = offset - now
                    if wait <= 0:
                        break
                    wait = min(wait, next_clock - now) if self.clock else wait
                    time.sleep(min(max(wait, 0.0), self.STOP_POLL_S))   # a stop is seen within one slice
                    if self.stop_requested:
                        break
                if self.stop_requested:
                    break
                self.publishers_[topic].publish(data)
                self.published += 1
                self.at_ns = log_time
            else:
                self.finished = not self.loop
            if not self.loop:
                break
        return self.published

    def interrupted_text(self, signame: str) -> str:
        """What a signal cut short: messages published of the bag's (for --loop: in which pass) and where."""
        total = sum(self.reader.topics[t].message_count for t in self.topics)
        start, end = self.reader.start_ns, self.reader.end_ns
        at = 0.0 if self.at_ns is None else (self.at_ns - start) * 1e-9
        if self.loop:
            done = self.published - (self.passes - 1) * total
            return (f'interrupted ({signame}) in pass {self.passes} of the loop: {self.published} messages '
                    f'published, {done} of {total} in this pass (t = {at:.3f} of {(end - start) * 1e-9:.3f} s)')
        return (f'interrupted ({signame}) after {self.published} of {total} messages '
                f'(t = {at:.3f} of {(end - start) * 1e-9:.3f} s)')


def _prog() -> str:
    """The command the user typed, for its error lines: replay.sh sets AFFINE_NH_PROG (as analyze.sh does)."""
    return os.environ.get('AFFINE_NH_PROG', 'replay_node')


def main(args=None) -> None:
    argv = sys.argv[1:] if args is None else args
    if argv and argv[0] == '--controller':
        sys.exit(replay_controller_main(argv[1:]))
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = ReplayNode()
    except (BagError, ValueError) as exc:  # ValueError: a parameter of the wrong type
        print(f'{_prog()}: error: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)

    received = []

    def on_signal(signum, _frame):
        received.append(signum)
        node.stop_requested = True
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        count = node.play()
    except BagError as exc:
        print(f'{_prog()}: error: {exc}', file=sys.stderr)
        sys.exit(2)
    if received and not node.finished:   # cut short (--loop: its only end): not "done", 128 + the signal
        print(f'{_prog()}: {node.interrupted_text(signal.Signals(received[0]).name)}', file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        sys.exit(128 + received[0])
    node.get_logger().info(f'replay done: {count} messages published')
    time.sleep(0.5)   # let reliable samples reach late readers before the publishers go away
    node.destroy_node()
    rclpy.try_shutdown()


# ------------------------------------------------------------------------ controller regression

class ControllerFailed(Exception):
    """The fresh controller_node could not start (exit_code 2: bad --set/--config) or died (1)."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


def _controller_output(output: list[str], lines: int = 30) -> str:
    return ''.join(output[-lines:]).rstrip()


def _stop_controller(controller: subprocess.Popen) -> None:
    """SIGINT to the controller's process group (if it still runs), SIGKILL after 10 s."""
    if controller.poll() is not None:
        return
    try:
        os.killpg(controller.pid, signal.SIGINT)
        controller.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(controller.pid, signal.SIGKILL)
        controller.wait()
    except ProcessLookupError:      # ended between poll() and killpg()
        controller.wait()


def _executable(package: str, executable: str) -> Path:
    from ament_index_python.packages import get_package_prefix
    return Path(get_package_prefix(package)) / 'lib' / package / executable


def _check_controller_system(bag: str, recorded: str, controller_args: list[str]) -> None:
    """BagError when the fresh controller would run another system than the bag's states were of (it would
    never answer, or answer for the wrong model): the system named, and --config to pass."""
    from affine_nh_core.config import ConfigError, build_model, load_config
    params = dict(a.split(':=', 1) for a in controller_args[1::2] if ':=' in a)   # ['-p', 'KEY:=VALUE', ...]
    try:
        cfg = load_config(params.get('config_file'), {k: v for k, v in params.items() if k.startswith('plant.')},
                          scenario=params.get('scenario'))
    except ConfigError:
        return   # the controller itself refuses it, with its message
    system = getattr(build_model(cfg), 'name', None)
    if recorded and system and recorded != system:
        raise BagError(f'{bag}: recorded from the system {recorded}, but the fresh controller would run {system}; '
                       f'pass the run\'s configuration: --config FILE (a configuration of {recorded})')


WALL_CLOCK_NS = 100_000_000 * 1_000_000_000   # stamps above this are wall-clock time (a realtime run)


def replay_controller(bag: str, controller_args: list[str], timeout_s: float = 10.0, log=print) -> dict:
    """Lock-step replay of a bag's state/reference into a fresh controller_node; compare tau.

    For each recorded state (header stamp t_k) that has a recorded control_input, publish the
    recorded reference stamped t_k, then the state (the recorded bytes), and wait for the new
    controller's control_input with state_stamp t_k before the next pair: the controller sees
    every pair once, in order, whatever the machine's speed.
    """
    from affine_nh_bag.analysis import CONTROL, REFERENCE, STATE, pick_topic, read_rows
    from mcap_ros2._dynamic import generate_dynamic

    reader = BagReader(bag)
    require_intact(reader, bag)
    names = {kind: pick_topic(reader, t) for kind, t in
             (('state', STATE), ('reference', REFERENCE), ('control', CONTROL))}
    missing = [k for k, v in names.items() if v is None]
    if missing:
        raise BagError(f'{bag}: no {", ".join(missing)} topic: a controller replay needs the recorded '
                       'state, reference and control_input')
    states, references, recorded = {}, {}, {}
    decoders = {}
    for topic, _, _, raw in reader.messages(topics=list(names.values())):
        kind = next(k for k, v in names.items() if v == topic)
        if kind not in decoders:
            t = reader.topics[topic]
            from affine_nh_bag import definitions
            schema_text = definitions.full_definition(t.type)
            decoders[kind] = generate_dynamic(t.type, schema_text)[t.type]
        msg = decoders[kind](raw)
        if kind == 'control':
            recorded.setdefault(_stamp(msg.state_stamp), [float(v) for v in msg.tau])
        else:
            (states if kind == 'state' else references).setdefault(_stamp(msg.header.stamp), raw)
    steps = [s for s in sorted(states) if s in recorded and s in references]
    if steps and steps[0] > WALL_CLOCK_NS:   # as the analysis tells a realtime bag from a lock-step one
        raise BagError(f'{bag}: a realtime recording (wall-clock stamps): its controller ran on its own timer, '
                       'with states of varying age, so a lock-step replay cannot reproduce its tau; '
                       '--controller compares lock-step bags (scripts/run_sim.sh --mode lockstep, the default)')
    if not steps:
        raise BagError(f'{bag}: no state with both a reference and a recorded control_input of the same stamp '
                       '(is this a lock-step bag?)')
    rows = read_rows(bag)   # the analysis' completeness rules (bag.sh info, analyze.sh): one home
    if rows.gaps:   # a fresh controller misses the periods of the gap: every period after it differs
        spans = ', '.join(f't = {g["start_s"]:.3f} .. {g["end_s"]:.3f} s' for g in rows.gaps)
        raise BagError(f'{bag} has a gap: no rows for {spans} (a dropped chunk?): '
                       '--controller needs every period from t = 0')
    _check_controller_system(bag, decoders['state'](states[steps[0]]).system, controller_args)

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node('replay_controller_check')
    from affine_nh_msgs.msg import ConstrainedState, ControlInput, Reference
    qos = {k: dict_to_profile(reader.topics[names[k]].qos_profiles) for k in names}
    pub_state = node.create_publisher(ConstrainedState, names['state'], qos['state'])
    pub_ref = node.create_publisher(Reference, names['reference'], qos['reference'])
    replies: dict[int, list[float]] = {}
    arrived = threading.Event()

    def on_control(msg):
        replies.setdefault(_stamp(msg.state_stamp), [float(v) for v in msg.tau])
        arrived.set()
    node.create_subscription(ControlInput, names['control'], on_control, qos['control'])
    namespace = names['state'].rsplit('/', 1)[0] or '/'
    argv = [str(_executable('affine_nh_controller', 'controller_node')), '--ros-args',
            '-r', f'__ns:={namespace}', '-p', 'mode:=lockstep', *controller_args]
    log(f'[replay] starting a fresh controller: {" ".join(argv)}')
    controller = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  start_new_session=True)
    output: list[str] = []
    threading.Thread(target=lambda: output.extend(controller.stdout), daemon=True).start()
    # controller_node is a managed node: configure, then activate it (as scripts/run_sim.sh does)
    lifecycle = subprocess.Popen([sys.executable, '-m', 'affine_nh_ros.lifecycle', '--timeout', '60',
                                  f'{namespace.rstrip("/")}/controller_node', 'configure', 'activate'],
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + 60
        while (pub_state.get_subscription_count() == 0 or pub_ref.get_subscription_count() == 0
               or node.count_publishers(names['control']) == 0):
            if controller.poll() is not None:
                time.sleep(0.1)   # the reader thread takes its last lines
                code = controller.returncode
                raise ControllerFailed(f'the fresh controller_node did not start (exit status {code}):\n'
                                       + _controller_output(output), 2 if code == 2 else 1)
            if lifecycle.poll() not in (None, 0):
                raise ControllerFailed('the fresh controller_node could not be activated:\n'
                                       + lifecycle.communicate()[0], 1)
            if time.monotonic() > deadline:
                raise BagError('controller_node did not subscribe to state/reference within 60 s:\n' + ''.join(output))
            time.sleep(0.05)
        while lifecycle.poll() is None:     # subscribed once configured; computing once active
            if controller.poll() is not None or time.monotonic() > deadline:
                raise ControllerFailed('the fresh controller_node was not activated:\n' + _controller_output(output), 1)
            time.sleep(0.05)
        if lifecycle.returncode != 0:
            raise ControllerFailed('the fresh controller_node could not be activated:\n' + lifecycle.communicate()[0], 1)
        log(f'[replay] {lifecycle.communicate()[0].strip()}')
        time.sleep(0.3)
        for i, stamp in enumerate(steps):
            arrived.clear()
            pub_ref.publish(references[stamp])
            pub_state.publish(states[stamp])
            wait_until = time.monotonic() + timeout_s
            while stamp not in replies:
                if controller.poll() is not None:
                    time.sleep(0.1)
                    code = controller.returncode
                    how = f'was killed by {signal.Signals(-code).name}' if code < 0 else f'exited with status {code}'
                    raise ControllerFailed(f'controller_node {how} at step {i} of {len(steps)}; nothing compared:\n'
                                           + _controller_output(output), 1)
                if time.monotonic() > wait_until:
                    raise BagError(f'no control_input for the state stamped {stamp * 1e-9:.9f} s (step {i}) '
                                   f'within {timeout_s} s')
                arrived.wait(0.05)
                arrived.clear()
    finally:
        _stop_controller(lifecycle)
        _stop_controller(controller)
        executor.shutdown(timeout_sec=1.0)
        spinner.join(timeout=2.0)
        node.destroy_node()
        rclpy.try_shutdown()
    max_diff, first_diff, differing = 0.0, None, 0
    for i, stamp in enumerate(steps):
        a, b = recorded[stamp], replies[stamp]
        if len(a) != len(b):
            d = float('inf')
        else:
            d = max((abs(x - y) for x, y in zip(a, b)), default=0.0)
        if a != b:
            differing += 1
            if first_diff is None:
                first_diff = (i, stamp, a, b)
        max_diff = max(max_diff, d)
    return {'steps': len(steps), 'max_abs_diff': max_diff, 'differing': differing, 'first_difference': first_diff,
            'incomplete': _incomplete(rows, steps)}


def _incomplete(rows, steps: list[int]) -> str | None:
    """None for a bag that holds the whole run; else why not and how many of the run's periods were compared
    (the run's periods: its requested duration x its control rate, as the analysis judges the early end)."""
    from affine_nh_bag.analysis import incomplete_text, is_complete
    if is_complete(rows):
        return None
    compared = f'{len(steps)} periods compared'
    if rows.ends_early and len(steps) > 1:
        rate = rows.control_rate_hz or 1e9 / statistics.median(b - a for a, b in zip(steps, steps[1:]))
        compared = f'{len(steps)} of {round(rows.ends_early["run_duration_s"] * rate)} periods compared'
    if rows.repaired and (rows.ends_early or rows.lost or rows.restarts_s):   # its long report: bag.sh info's
        return f'{incomplete_text(dataclasses.replace(rows, repaired=""))}: {compared} (a repaired bag)'
    return f'{incomplete_text(rows)}: {compared}'


def _stamp(t) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def replay_controller_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog='replay.sh --controller',
                                description='Replay a lock-step bag into a fresh controller_node and compare tau.')
    p.add_argument('bag')
    p.add_argument('--config', help='config_file parameter for the controller (the recorded run\'s configuration)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='controller parameter override, e.g. --set controller.ks=2 (repeatable)')
    p.add_argument('--timeout', type=float, default=10.0, help='s to wait for each control_input')
    a = p.parse_args(argv)
    from affine_nh_ros.parameters import check_parameter_key, check_parameter_value  # the node parameters' one list
    controller_args = []
    if a.config:
        from affine_nh_core.errors import ConfigError
        from affine_nh_core.inputs import check_input_file
        try:  # the shared check of an input file: a FIFO or directory is refused here, not in the node
            check_input_file(a.config, '--config')
        except ConfigError as exc:
            print(f'replay.sh --controller: error: {exc}', file=sys.stderr)
            return 2
        controller_args += ['-p', f'config_file:={Path(a.config).resolve()}']
    for item in a.set:
        key, _, value = item.partition('=')
        problem = (f'expected KEY=VALUE, got {item!r}' if not key or not value
                   else check_parameter_key(key, ['controller_node']) or check_parameter_value(key, value))
        if problem:
            print(f'replay.sh --controller: error: --set {item}: {problem}', file=sys.stderr)
            return 2
        controller_args += ['-p', f'{key}:={value}']
    try:
        result = replay_controller(a.bag, controller_args, a.timeout,
                                   log=lambda s: print(s, file=sys.stderr))
    except BagError as exc:
        print(f'replay.sh --controller: error: {exc}', file=sys.stderr)
        return 2
    except ControllerFailed as exc:
        print(f'replay.sh --controller: error: {exc}', file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:  # Ctrl-C: replay_controller's cleanup has stopped the controller
        print('replay.sh --controller: interrupted (SIGINT): the fresh controller was stopped; nothing compared',
              file=sys.stderr)
        return 130
    print(f'[replay] {result["steps"]} lock-step periods replayed into a fresh controller: '
          f'max |tau_replayed - tau_recorded| = {result["max_abs_diff"]:.3e}, '
          f'{result["differing"]} periods differ')
    if result['differing']:
        i, stamp, a_tau, b_tau = result['first_difference']
        print(f'[replay] first difference at period {i} (t = {stamp * 1e-9:.9f} s): recorded {a_tau}, '
              f'replayed {b_tau}')
        print(f'replay.sh --controller: the fresh controller does not reproduce the recorded tau: '
              f'{result["differing"]} of {result["steps"]} periods differ, the first at period {i} (see stdout)',
              file=sys.stderr)
        code = 1
    elif result['incomplete']:
        print(f'[replay] tau reproduced bit for bit for the {result["steps"]} periods in the bag; '
              'the bag is incomplete (see stderr)')
        code = 1
    else:
        print('[replay] tau reproduced bit for bit')
        code = 0
    if result['incomplete']:   # no run reports success on incomplete data (docs/bags.md, "Replay")
        print(f'replay.sh --controller: {a.bag} is incomplete: {result["incomplete"]}', file=sys.stderr)
    return code


if __name__ == '__main__':
    main()
