"""Run a ROS executable of this workspace with a publish counter: the publishing side's own count.

    count_publish.py PACKAGE EXECUTABLE [ARGS...]

Resolves the executable's console_scripts entry point (what `ros2 run` executes), wraps
rclpy.publisher.Publisher.publish so that every call is counted per topic, and prints
`published-count TOPIC N` for every topic when the process exits (normally or on SIGINT).
"""

import atexit
import sys
from collections import Counter
from importlib.metadata import entry_points

import rclpy.publisher

COUNTS: Counter = Counter()
_original = rclpy.publisher.Publisher.publish


def _counting_publish(self, msg):
    _original(self, msg)
    COUNTS[self.topic_name] += 1


def _report():
    for topic, n in sorted(COUNTS.items()):
        print(f'published-count {topic} {n}', flush=True)


def main() -> None:
    package, executable = sys.argv[1], sys.argv[2]
    rclpy.publisher.Publisher.publish = _counting_publish
    atexit.register(_report)
    matches = [ep for ep in entry_points(group='console_scripts') if ep.name == executable
               and ep.value.startswith(package + '.')]
    if not matches:
        raise SystemExit(f'count_publish: no console script {executable} of {package}')
    sys.argv = [executable] + sys.argv[3:]
    result = matches[0].load()()
    sys.exit(result)


if __name__ == '__main__':
    main()
