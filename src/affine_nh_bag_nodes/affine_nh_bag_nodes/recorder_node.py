"""recorder_node: record topics to a rosbag2-layout MCAP bag, off the DDS callback path.

Raw (serialized) subscriptions: the DDS callback only puts (topic, bytes, receive time, source
time) on a queue; a writer thread puts them into MCAP chunks (zstd) and writes each finished chunk
straight to the file. Topics are found by name list and/or regex, re-scanning the graph every
``discovery_period`` s, and subscribed with QoS matching their publishers, whose offered QoS is
recorded. Lost messages (queue overflow, DDS message-lost events, gaps in a publisher's sequence
numbers) are counted, published on
``status_topic`` as affine_nh_msgs/RecorderStatus and written to metadata.yaml custom_data.
SIGINT or SIGTERM finalise the bag (summary, index, metadata.yaml) and exit 0.

Parameters: output (bag directory; default rosbag2_<UTC time>), topics (string list), regex
(default: every topic of the suite, ``^/affine_nh/.*`` and ``/clock``), suite (subscribe at once to
the topics of docs/architecture.md under ``namespace``, before their publishers exist, so that a
run started after the recorder is recorded from its first message), discovery_period,
queue_size, qos_depth, chunk_size, compression, max_chunk_interval, status_period, status_topic,
gap_min (s; a topic silent for longer than max(gap_min, 10 of its intervals) is reported as a gap in
RecorderStatus, the log and metadata.yaml), if_exists (fail: an existing output is an error; new:
record to the first free <output>_2, <output>_3, ... instead, so that a restarted recorder makes a
second bag and never touches the first), run_duration (s, the run's requested duration; run_sim.sh
sets it; written to custom_data so that analysis can tell a run whose data ends early; 0: not known),
run_control_rate (Hz) and run_scenario (its name), set and written the same way (analysis: the rate of a
one-row run, and a --scenario/--config that contradicts the run's; 0 / empty: not known)."""

from __future__ import annotations

import json
import os
import queue
import re
import select
import signal
import struct
import sys
import threading
import time
from datetime import datetime, timezone

import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from affine_nh_bag import definitions
from affine_nh_bag.bagfile import BagError, BagWriter
from affine_nh_bag.gaps import GAP_MIN_S, GapFinder
from affine_nh_bag_nodes.ros_qos import profile_to_dict, request_for_offers
from affine_nh_ros.signals import ignore_from_now
from affine_nh_ros.topics import CLOCK_TOPIC, DEFAULT_NAMESPACE, RECORDER_STATUS_TOPIC, SUITE_TOPICS

def _declare(node: Node, name: str, default):
    """A parameter that accepts 2 as well as 2.0 (dynamic typing), so `-p rate:=2` works."""
    from rcl_interfaces.msg import ParameterDescriptor
    return node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))


DEFAULT_REGEX = rf'^({re.escape(DEFAULT_NAMESPACE)}/.*|{re.escape(CLOCK_TOPIC)})$'
_STAMP = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')
_STOP = object()


def header_stamp_ns(data: bytes) -> int | None:
    """The leading stamp (header.stamp, Clock.clock, ...) of a CDR message, in ns (bytes 4..12)."""
    if len(data) < 12:
        return None
    sec, nanosec = (_STAMP if data[1] == 1 else _STAMP_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


class RecorderNode(Node):
    """Subscribes, enqueues, and owns the writer thread that fills the bag."""

    def __init__(self, node_name: str = 'recorder', **kwargs: object) -> None:
        super().__init__(node_name, **kwargs)   # kwargs: rclpy Node's (namespace, parameter_overrides, ...)
        default_name = 'rosbag2_' + datetime.now(timezone.utc).strftime('%Y_%m_%d-%H_%M_%S')
        self.output = _declare(self, 'output', default_name).value
        self.topic_list = list(_declare(self, 'topics', ['']).value or [])
        self.topic_list = [t for t in self.topic_list if t]
        regex = _declare(self, 'regex', '').value
        suite = bool(_declare(self, 'suite', False).value)
        namespace = str(_declare(self, 'namespace', DEFAULT_NAMESPACE).value).rstrip('/')
        if not regex and not self.topic_list:
            regex = DEFAULT_REGEX
        self.regex = re.compile(regex) if regex else None
        self.queue_size = int(_declare(self, 'queue_size', 200000).value)
        self.qos_depth = int(_declare(self, 'qos_depth', 5000).value)   # >= the lock-step publishers' depth
        discovery_period = float(_declare(self, 'discovery_period', 0.25).value)
        status_period = float(_declare(self, 'status_period', 1.0).value)
        status_topic = _declare(self, 'status_topic', f'{DEFAULT_NAMESPACE}/{RECORDER_STATUS_TOPIC}').value
        chunk_size = int(_declare(self, 'chunk_size', 512 * 1024).value)
        compression = _declare(self, 'compression', 'zstd').value
        max_chunk_interval = float(_declare(self, 'max_chunk_interval', 1.0).value)
        self.gaps = GapFinder(float(_declare(self, 'gap_min', GAP_MIN_S).value))
        self.output = free_output(self.output, str(_declare(self, 'if_exists', 'fail').value))
        self.run_duration = float(_declare(self, 'run_duration', 0.0).value)
        self.run_control_rate = float(_declare(self, 'run_control_rate', 0.0).value)
        self.run_scenario = str(_declare(self, 'run_scenario', '').value)

        self.writer = BagWriter(self.output, chunk_size=chunk_size, compression=compression,
                                max_chunk_interval_s=max_chunk_interval)
        self.topics: list[str] = []           # index -> topic name
        self.types: list[str] = []
        self.received: list[int] = []
        self.written: list[int] = []
        # lost per topic = dropped by the full queue + max(DDS message-lost events, publication sequence gaps)
        self._queue_lost: list[int] = []
        self._event_lost: list[int] = []
        self._sequence_lost: list[int] = []
        self._last_sequence: list[int] = []   # the publisher's sequence number of the last message (0: none)
        self._matched: list[int] = []      # matched publishers (on_matched)
        self._has_header: list[bool] = []
        self._channel: list[int] = []
        self._subs = {}
        self._registered: list[bool] = []
        self.timing: list[int | None] = [None, None]  # wall ns of the first take, of the last write
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._writer_error: BaseException | None = None
        self._thread = threading.Thread(target=self._write_loop, name='bag-writer', daemon=True)
        self._thread.start()

        from affine_nh_msgs.msg import RecorderStatus
        self._status_type = RecorderStatus
        self._status_pub = self.create_publisher(RecorderStatus, status_topic, 10)
        self.create_timer(discovery_period, self._discover)
        self.create_timer(status_period, self._publish_status)
        self.get_logger().info(f'recording to {self.writer.path} '
                               f'(topics {self.topic_list or "-"}, regex {regex or "-"})')
        if suite:  # subscribe now, before the nodes start: nothing they publish is missed (in the table's order)
            for suffix, (type_name, latched) in SUITE_TOPICS.items():
                name = suffix if suffix.startswith('/') else f'{namespace}/{suffix}'
                self._subscribe(name, type_name, None, latched)
        self._discover()

    # -- discovery (executor thread) -----------------------------------------------------------
    def _wanted(self, name: str) -> bool:
        return name in self.topic_list or bool(self.regex and self.regex.match(name))

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._subs or not self._wanted(name) or not types:
                continue
            offers = self.get_publishers_info_by_topic(name)
            if not offers:
                continue  # no publisher yet: its QoS is unknown; try again at the next scan
            self._subscribe(name, types[0], offers)

    def _subscribe(self, name: str, type_name: str, offers, latched: bool = False) -> None:
        """Subscribe raw. With offers (publishers seen) the channel is registered now, with their QoS;
        without (a suite topic subscribed before its publisher exists) at its first message."""
        try:
            msg_class = _import_type(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().error(f'{name}: cannot subscribe to type {type_name} ({exc}); not recorded')
            self._subs[name] = None
            return
        index = len(self.topics)
        self.topics.append(name)
        self.types.append(type_name)
        self.received.append(0)
        self.written.append(0)
        for counts in (self._queue_lost, self._event_lost, self._sequence_lost, self._last_sequence,
                       self._matched):
            counts.append(0)
        self._has_header.append(definitions.starts_with_stamp(type_name))
        self._channel.append(-1)
        self._registered.append(False)
        if offers:
            self._register(index, offers)
        q, limit, received, queue_lost, registered = (self._queue, self.queue_size, self.received, self._queue_lost,
                                                      self._registered)

        cell = []  # the subscription, once created
        timing = self.timing

        def on_message(data, info, index=index):
            if not registered[index]:  # first message of a pre-subscribed topic: its QoS is known now
                self._register(index, self.get_publishers_info_by_topic(name))
            if timing[0] is None:
                timing[0] = time.time_ns()
            # This message, then whatever else is already waiting on this subscription (up to a
            # bound): one executor round per burst instead of one per message.
            handle, msg_type = cell[0].handle, cell[0].msg_type
            for burst in range(256):
                if burst:
                    with handle:
                        taken = handle.take_message(msg_type, True)
                    if taken is None:
                        return
                    data, info = taken
                received[index] += 1
                self._follow_sequence(index, info.get('publication_sequence_number', 0))
                if q.qsize() >= limit:
                    queue_lost[index] += 1
                else:
                    q.put((index, data, info['received_timestamp'] or time.time_ns(), info['source_timestamp']))

        def on_lost(event, index=index):
            self._event_lost[index] += event.total_count_change

        def on_matched(event, name=name, index=index):
            self._matched[index] = event.current_count
            self.get_logger().info(f'matched {name}: {event.current_count} publisher(s)')

        try:
            events = SubscriptionEventCallbacks(message_lost=on_lost, matched=on_matched)
        except TypeError:
            events = None
        if offers:
            qos = request_for_offers([o.qos_profile for o in offers], self.qos_depth)
        else:
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else self.qos_depth,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        self._subs[name] = self.create_subscription(
            msg_class, name, on_message, qos, raw=True, event_callbacks=events)
        cell.append(self._subs[name])
        self.get_logger().info(
            f'subscribed to {name} [{type_name}] ({qos.reliability.name.lower()}, '
            f'{qos.durability.name.lower()}, {len(offers) if offers else "no"} publisher(s) yet)')

    @property
    def lost(self) -> list[int]:
        """Messages lost per topic. A publisher dropped from discovery and found again (a process stopped past
        its DDS lease) sends on with no message-lost event: only the gap in its sequence numbers shows it."""
        return [q + max(e, s) for q, e, s in zip(self._queue_lost, self._event_lost, self._sequence_lost)]

    def _follow_sequence(self, index: int, sequence: int) -> None:
        """Count the messages a topic's one publisher sent between two received (its sequence numbers: one
        per message written). With several publishers their numbers interleave: not counted then."""
        last = self._last_sequence[index]
        if self._matched[index] > 1 or not sequence:
            self._last_sequence[index] = 0
            return
        if last and sequence > last + 1:
            self._sequence_lost[index] += sequence - last - 1
        self._last_sequence[index] = sequence

    def _register(self, index: int, offers) -> None:
        """Queue the channel registration (it reaches the writer before any message of the topic)."""
        if self._registered[index]:
            return
        self._registered[index] = True
        type_name = self.types[index]
        profiles = [profile_to_dict(o.qos_profile) for o in offers] or None
        type_hash = getattr(offers[0], 'topic_type_hash', None) if offers else None
        type_hash = str(type_hash) if type_hash else definitions.type_hash(type_name)
        self._queue.put(('topic', index, self.topics[index], type_name, profiles, type_hash))

    # -- writer thread ---------------------------------------------------------------------------
    def _write_loop(self) -> None:
        writer, q = self.writer, self._queue
        try:
            while True:
                try:
                    item = q.get(timeout=0.2)
                except queue.Empty:
                    writer.maybe_flush()
                    continue
                if item is _STOP:
                    return
                if item[0] == 'topic':
                    _, index, name, type_name, profiles, type_hash = item
                    self._channel[index] = writer.add_topic(name, type_name, profiles, type_hash)
                    continue
                index, data, log_time, source_time = item
                publish_time = header_stamp_ns(data) if self._has_header[index] else None
                writer.write(self._channel[index], data, log_time,
                             source_time if publish_time is None else publish_time)
                self.written[index] += 1
                gap = self.gaps.add(self.topics[index], publish_time or source_time or log_time)
                if gap is not None:
                    self.get_logger().warning(f'gap in {self.topics[index]}: no message for '
                                              f'{(gap[1] - gap[0]) * 1e-9:.3f} s (stamps {gap[0]} to {gap[1]} ns)')
                self.timing[1] = time.time_ns()
        except BaseException as exc:  # keep the error for the final report; stop writing
            self._writer_error = exc
            self.get_logger().error(f'bag writer failed: {type(exc).__name__}: {exc}')

    # -- status ---------------------------------------------------------------------------------
    def _publish_status(self) -> None:
        msg = self._status_type()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.bag_path = str(self.writer.path)
        msg.topics = list(self.topics)
        msg.received = list(self.received)
        msg.written = list(self.written)
        msg.lost = list(self.lost)
        msg.bytes_written = int(self.writer.bytes_written)
        gaps = self.gaps.as_list()
        msg.gap_topics = [g['topic'] for g in gaps]
        msg.gap_starts = [_time_msg(g['start_ns']) for g in gaps]
        msg.gap_ends = [_time_msg(g['end_ns']) for g in gaps]
        self._status_pub.publish(msg)

    def custom_data(self) -> dict[str, str]:
        return {
            'affine_nh.recorder': 'affine_nh_bag_nodes recorder_node',
            'affine_nh.received': json.dumps(dict(zip(self.topics, self.received))),
            'affine_nh.written': json.dumps(dict(zip(self.topics, self.written))),
            'affine_nh.lost': json.dumps(dict(zip(self.topics, self.lost))),
            'affine_nh.queue_size': str(self.queue_size),
            'affine_nh.first_take_ns': str(self.timing[0] or 0),
            'affine_nh.last_write_ns': str(self.timing[1] or 0),
            'affine_nh.gaps': json.dumps(self.gaps.as_list()),
            **({'affine_nh.run_duration_s': repr(self.run_duration)} if self.run_duration > 0 else {}),
            **({'affine_nh.run_control_rate_hz': repr(self.run_control_rate)} if self.run_control_rate > 0 else {}),
            **({'affine_nh.run_scenario': self.run_scenario} if self.run_scenario else {}),
        }

    def finish(self) -> dict:
        """Stop taking messages, drain the queue, finalise the bag."""
        for sub in self._subs.values():
            if sub is not None:
                self.destroy_subscription(sub)
        self._subs = {name: None for name in self._subs}
        for index, name in enumerate(self.topics):  # subscribed, nothing came: list it with 0 messages
            if not self._registered[index]:
                self._register(index, self.get_publishers_info_by_topic(name))
        self._queue.put(_STOP)
        self._thread.join()
        return self.writer.close(self.custom_data())


def free_output(output: str, if_exists: str) -> str:
    """The bag directory to write: `output`, or with if_exists 'new' the first free output_2, output_3, ..."""
    if if_exists not in ('fail', 'new'):
        raise ValueError(f"parameter if_exists: must be 'fail' or 'new', got {if_exists!r}")
    if if_exists == 'fail' or not os.path.exists(output):
        return output
    n = 2
    while os.path.exists(f'{output.rstrip("/")}_{n}'):
        n += 1
    return f'{output.rstrip("/")}_{n}'


def _time_msg(ns: int):
    from builtin_interfaces.msg import Time
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def _import_type(type_name: str):
    package, kind, name = definitions.normalize_type(type_name).split('/')
    module = __import__(f'{package}.{kind}', fromlist=[name])
    return getattr(module, name)


def main(args=None) -> None:
    stop = threading.Event()
    received_signal = []
    wakeup_read, wakeup_write = os.pipe()     # the C handler's byte wakes the main loop's select at once
    os.set_blocking(wakeup_write, False)

    def on_signal(signum, _frame):
        """Only records the signal. A handler runs in the main thread between two bytecodes, and may so run
        inside stop.wait() while that holds the Event's lock: stop.set() here then blocked on that lock for
        ever (a recorder that SIGTERM then SIGINT left hung until SIGKILL, under load)."""
        received_signal.append(signal.Signals(signum).name)

    # before rclpy.init: a signal during start-up still ends the recorder cleanly once it is built
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    signal.set_wakeup_fd(wakeup_write, warn_on_full_buffer=False)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = RecorderNode()
    except (BagError, ValueError, re.error) as exc:  # ValueError: a parameter of the wrong type
        print(f'recorder_node: error: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    def spin() -> None:
        """The executor's loop, ended by `stop` in this thread: an executor shut down from another thread
        while it spins may trigger a destroyed guard condition (an rclpy traceback in the log)."""
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)

    spinner = threading.Thread(target=spin, name='executor', daemon=True)
    spinner.start()
    while not received_signal and node._writer_error is None:
        if select.select([wakeup_read], [], [], 0.2)[0]:
            os.read(wakeup_read, 64)
    ignore_from_now()   # the stop has begun; a later signal must not end the process by it (-15, -2)
    stop.set()
    spinner.join(timeout=5.0)
    executor.shutdown(timeout_sec=2.0)
    try:
        info = node.finish()['rosbag2_bagfile_information']
    except (OSError, BagError) as exc:  # e.g. the disk filled up: the complete chunks are on disk
        print(f'recorder_node: error: cannot finalise {node.writer.path}: {exc}; '
              f'`scripts/bag.sh repair {node.writer.path}` recovers the complete chunks', file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(1)
    lost = sum(node.lost)
    node.get_logger().info(
        f'bag finalised ({received_signal[0] if received_signal else "writer error"}): '
        f'{node.writer.path}: {info["message_count"]} messages on {len(node.topics)} topics, '
        f'{lost} lost')
    node.destroy_node()
    rclpy.try_shutdown()
    sys.exit(1 if node._writer_error is not None else 0)


if __name__ == '__main__':
    main()
