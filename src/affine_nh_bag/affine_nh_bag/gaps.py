"""Gaps in a recorded topic: a topic that was arriving regularly stops for a while (a network
partition, a publisher that died and came back), found from the message stamps.

One rule, used by recorder_node while it records (RecorderStatus, metadata.yaml) and by
`bag.sh info` on any bag: the interval between two consecutive messages of a topic is a gap when
it is longer than max(min_gap, GAP_PERIODS x the topic's typical interval), the typical interval
being a running mean of the intervals that were not gaps. A topic's first interval only sets its
typical interval, and a topic published once (a latched path) has none.
"""
from __future__ import annotations

from datetime import datetime, timezone

GAP_MIN_S = 0.5          # shorter silences are scheduling hiccups, not lost links
GAP_PERIODS = 10.0       # ... and so are silences of fewer than this many typical intervals
_MEAN_WEIGHT = 1.0 / 16.0
_YEAR_2001_NS = 978_307_200 * 10**9


class GapFinder:
    """Streaming gap detection over (topic, time ns); `gaps` maps topic -> [(start_ns, end_ns), ...]."""

    def __init__(self, min_gap_s: float = GAP_MIN_S) -> None:
        if not min_gap_s > 0.0:
            raise ValueError(f'gap_min must be > 0 s, got {min_gap_s!r}')
        self.min_gap_ns = int(min_gap_s * 1e9)
        self.gaps: dict[str, list[tuple[int, int]]] = {}
        self.first: dict[str, int] = {}      # topic -> time of its first message
        self._last: dict[str, int] = {}
        self._interval: dict[str, float] = {}

    def add(self, topic: str, time_ns: int) -> tuple[int, int] | None:
        """Account one message; returns (start_ns, end_ns) when it ends a gap."""
        last = self._last.get(topic)
        if last is None:
            self.first[topic] = time_ns
        if last is None or time_ns > last:
            self._last[topic] = time_ns
        if last is None or time_ns <= last:
            return None
        dt = time_ns - last
        interval = self._interval.get(topic)
        if interval is not None and dt > max(self.min_gap_ns, GAP_PERIODS * interval):
            gap = (last, time_ns)
            self.gaps.setdefault(topic, []).append(gap)
            return gap
        self._interval[topic] = dt if interval is None else interval + _MEAN_WEIGHT * (dt - interval)
        return None

    def as_list(self) -> list[dict]:
        """Every gap, in time order: {'topic', 'start_ns', 'end_ns', 'seconds'}."""
        rows = [{'topic': topic, 'start_ns': start, 'end_ns': end, 'seconds': (end - start) * 1e-9}
                for topic, spans in self.gaps.items() for start, end in spans]
        return sorted(rows, key=lambda r: (r['start_ns'], r['topic']))


def format_gaps(gaps: list[dict], first_ns: int) -> str:
    """The `Gaps:` block of bag.sh info: UTC (for wall-clock stamps) and t from the first stamp `first_ns`."""
    if not gaps:
        return 'Gaps:         none (no topic went silent for longer than ' \
               f'max({GAP_MIN_S:g} s, {GAP_PERIODS:g} of its intervals))'
    lines = [f'Gaps:         {len(gaps)} (a topic silent for longer than max({GAP_MIN_S:g} s, '
             f'{GAP_PERIODS:g} of its intervals); no message of it exists in these spans)']
    width = max(len(g['topic']) for g in gaps)
    for g in gaps:
        wall = ''
        if g['start_ns'] > _YEAR_2001_NS:   # wall-clock stamps (realtime), not simulated time
            start, end = (datetime.fromtimestamp(g[k] * 1e-9, timezone.utc).strftime('%H:%M:%S.%f')[:-3]
                          for k in ('start_ns', 'end_ns'))
            wall = f'{start} - {end} UTC, '
        lines.append(f'  {g["topic"]:<{width}}  {g["seconds"]:8.3f} s missing ({wall}t = '
                     f'{(g["start_ns"] - first_ns) * 1e-9:.3f} to {(g["end_ns"] - first_ns) * 1e-9:.3f} s)')
    return '\n'.join(lines)
