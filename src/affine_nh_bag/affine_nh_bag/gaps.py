"""Gaps in a recorded topic: a topic that was arriving regularly stops for a while (a network
partition, a publisher that died and came back), found from the message stamps.

One rule, used by recorder_node while it records (RecorderStatus, metadata.yaml) and by
`bag.sh info` on any bag: the interval between two consecutive messages of a topic is a gap when
it is longer than max(min_gap, GAP_PERIODS x the topic's mean interval so far), judged once the
topic has MIN_MESSAGES messages. The mean over the whole topic, not a recent one, so that a topic
with two publishers (intervals of 5 ms and 995 ms alternating) has no gaps, and an early short
interval does not make every later one look long.
"""
from __future__ import annotations

from datetime import datetime, timezone

GAP_MIN_S = 0.5          # shorter silences are scheduling hiccups, not lost links
GAP_PERIODS = 10.0       # ... and so are silences of fewer than this many typical intervals
MIN_MESSAGES = 10       # fewer messages give no mean interval to judge by
_YEAR_2001_NS = 978_307_200 * 10**9
WALL_CLOCK_NS = 100_000_000 * 10**9   # stamps past 1973 are wall-clock time (a realtime run), not simulated time


class GapFinder:
    """Streaming gap detection over (topic, time ns); `gaps` maps topic -> [(start_ns, end_ns), ...]."""

    def __init__(self, min_gap_s: float = GAP_MIN_S) -> None:
        if not min_gap_s > 0.0:
            raise ValueError(f'gap_min must be > 0 s, got {min_gap_s!r}')
        self.min_gap_ns = int(min_gap_s * 1e9)
        self.gaps: dict[str, list[tuple[int, int]]] = {}
        self.first: dict[str, int] = {}      # topic -> time of its first message
        self._last: dict[str, int] = {}
        self._count: dict[str, int] = {}

    def add(self, topic: str, time_ns: int) -> tuple[int, int] | None:
        """Account one message; returns (start_ns, end_ns) when it ends a gap."""
        last = self._last.get(topic)
        if last is None:
            self.first[topic], self._last[topic], self._count[topic] = time_ns, time_ns, 1
            return None
        if time_ns <= last:           # a repeated or older stamp (a second publisher's, a re-send)
            return None
        count = self._count[topic]
        mean_interval = (last - self.first[topic]) / (count - 1) if count > 1 else 0.0
        self._last[topic], self._count[topic] = time_ns, count + 1
        if count >= MIN_MESSAGES and time_ns - last > max(self.min_gap_ns, GAP_PERIODS * mean_interval):
            gap = (last, time_ns)
            self.gaps.setdefault(topic, []).append(gap)
            return gap
        return None

    def as_list(self) -> list[dict]:
        """Every gap, in time order: {'topic', 'start_ns', 'end_ns', 'seconds'}."""
        # copies first: recorder_node's status timer reads while its writer thread adds
        rows = [{'topic': topic, 'start_ns': start, 'end_ns': end, 'seconds': (end - start) * 1e-9}
                for topic, spans in list(self.gaps.items()) for start, end in list(spans)]
        return sorted(rows, key=lambda r: (r['start_ns'], r['topic']))


def run_origin_ns(first_row_ns: int, first_state_ns: int | None = None) -> int:
    """t = 0 of a run, for the analysis (summary.json, run_sim.sh's messages) and bag.sh info alike: with
    wall-clock stamps (realtime) the first state, the run's start (the plant's run.duration and the reference
    count from it), or an earlier row; with simulated time 0 (t is the stamp)."""
    if first_row_ns <= WALL_CLOCK_NS:
        return 0
    return first_row_ns if first_state_ns is None else min(first_row_ns, first_state_ns)


def format_gaps(gaps: list[dict], first_ns: int, origin: str = 'the first stamp') -> str:
    """The `Gaps:` block of bag.sh info: UTC (for wall-clock stamps) and t from `first_ns`, which is `origin`."""
    if not gaps:
        return 'Gaps:         none (no topic went silent for longer than ' \
               f'max({GAP_MIN_S:g} s, {GAP_PERIODS:g} of its intervals))'
    lines = [f'Gaps:         {len(gaps)} (a topic silent for longer than max({GAP_MIN_S:g} s, '
             f'{GAP_PERIODS:g} of its intervals); no message of it exists in these spans; t from {origin})']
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
