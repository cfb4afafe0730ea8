"""Shared pieces of the bag tests: start the recorder, publishers, and read bags independently."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
PUBLISHER = Path(__file__).resolve().parent / 'publisher.py'
BAG_SH = REPO / 'scripts' / 'bag.sh'


def start_recorder(ros_process, output: Path, *params: str):
    args = ['--ros-args', '-p', f'output:={output}']
    for p in params:
        args += ['-p', p]
    rec = ros_process('affine_nh_bag_nodes', 'recorder_node', *args)
    rec.wait_for_output(r'recording to', timeout=30)
    return rec


def wait_subscribed(rec, topic: str, timeout: float = 30) -> None:
    rec.wait_for_output(rf'subscribed to {re.escape(topic)} ', timeout=timeout)


def published_count(pub, topic: str, timeout: float) -> int:
    match = pub.wait_for_output(rf'^published {re.escape(topic)} (\d+)', timeout=timeout)
    return int(match.group(1))


def read_with_rosbags(bag: Path) -> dict[str, list]:
    """{topic: [(log_time, decoded message), ...]} via the independent rosbags AnyReader."""
    from rosbags.highlevel import AnyReader
    out: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for conn in reader.connections:
            out.setdefault(conn.topic, [])
        for conn, timestamp, raw in reader.messages():
            out[conn.topic].append((timestamp, reader.deserialize(raw, conn.msgtype)))
    return out


def read_with_mcap(mcap_file: Path) -> dict[str, list]:
    """{topic: [(log_time, publish_time, decoded message), ...]} via mcap + mcap-ros2-support."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out: dict[str, list] = {}
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for channel in summary.channels.values():
            out.setdefault(channel.topic, [])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            out[channel.topic].append((message.log_time, message.publish_time, decoded))
    return out


def metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def bag_sh(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(BAG_SH), *map(str, args)], capture_output=True, text=True, timeout=timeout)


def python_bin() -> str:
    return sys.executable


#: a writer that writes a few chunks of a bag, says 'ready' and waits for its stdin to close (a recording
#: in progress), then finalises the bag
_WRITER = """
import sys
from affine_nh_bag.bagfile import BagWriter
w = BagWriter(sys.argv[1], chunk_size=1024)
cid = w.add_topic('/affine_nh/probe', 'std_msgs/msg/String')
for i in range(400):
    w.write(cid, b'\\x00\\x01\\x00\\x00' + bytes(40), 1_000_000_000 + i * 1_000_000)
print('ready', flush=True)
sys.stdin.read()
w.close()
print('closed', flush=True)
"""


def user_env() -> dict:
    """The environment without ROS_DOMAIN_ID (the user's)."""
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    return env


def start_writer(bag: Path) -> subprocess.Popen:
    """A process writing the bag `bag` right now (BagWriter); close its stdin to finalise it."""
    proc = subprocess.Popen([sys.executable, '-c', _WRITER, str(bag)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=user_env())
    assert proc.stdout.readline().strip() == 'ready'
    return proc
