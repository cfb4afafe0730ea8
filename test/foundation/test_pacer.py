"""The pacers' trigger rules (affine_nh_ros.pacer), fed arrivals and ticks by hand with a fake clock.

Only the rules are tested here; the nodes' behaviour under each pacer runs over DDS in test/nodes,
test/network and test/mavlink.
"""
from __future__ import annotations

import numpy as np
import pytest

from affine_nh_ros.pacer import (ArrivalPacer, FixedRatePacer, LockstepPacer, LockstepPlantPacer, StatePacer,
                                 TimerPacer, make_controller_pacer, make_plant_pacer)

MS = 1_000_000


class FakeController:
    """Records what a pacer asks of the controller; `ready` says whether update finds its inputs."""

    def __init__(self):
        self.calls, self.timers, self.now, self.ready = [], [], 0, True

    def update(self, time_ns, period_ns):
        self.calls.append(("update", time_ns, period_ns))
        return self.ready

    def watch(self, time_ns):
        self.calls.append(("watch", time_ns))

    def resend(self):
        self.calls.append(("resend",))

    def create_timer(self, period_s, callback):
        self.timers.append((period_s, callback))
        return len(self.timers)

    def destroy_timer(self, timer):
        self.timers[timer - 1] = None

    def get_clock(self):
        node = self

        class Clock:
            def now(self):
                return type("T", (), {"nanoseconds": node.now})()
        return Clock()


def test_factory_picks_the_policy():
    node = FakeController()
    assert isinstance(make_controller_pacer(node, "lockstep", "timer", 1000.0, 0.5), LockstepPacer)
    assert isinstance(make_controller_pacer(node, "realtime", "timer", 1000.0, 0.5), TimerPacer)
    assert isinstance(make_controller_pacer(node, "realtime", "arrival", 1000.0, 0.5), ArrivalPacer)
    pacer = make_controller_pacer(node, "realtime", "state", 500.0, 0.25)
    assert isinstance(pacer, StatePacer) and pacer.period_ns == 2 * MS and pacer.phase_ns == MS // 2
    assert pacer.period_s == 1.0 / 500.0     # the timer gets the period in s as the nodes computed it


def test_lockstep_once_per_stamp_when_state_and_reference_are_there():
    node = FakeController()
    pacer = LockstepPacer(node, MS)
    pacer.on_state(0)                        # not started: nothing
    assert node.calls == []
    pacer.start()
    node.ready = False                       # the reference of t = 0 not there yet
    pacer.on_state(0)
    assert node.calls == [("update", 0, MS)]
    node.ready = True
    pacer.on_reference(0)                    # now it is: computed
    pacer.on_reference(MS)                   # a reference ahead of the state: nothing more for t = 0
    assert node.calls == [("update", 0, MS), ("update", 0, MS)]
    pacer.on_state(0)                        # the plant re-published t = 0: the same answer again
    assert node.calls[-1] == ("resend",)
    pacer.on_state(MS)                       # the next stamp, its reference already there
    assert node.calls[-1] == ("update", MS, MS) and len(node.calls) == 4


def test_lockstep_repeated_state_not_yet_answered_is_tried_again():
    node = FakeController()
    pacer = LockstepPacer(node, MS)
    pacer.start()
    node.ready = False
    pacer.on_state(0)
    pacer.on_state(0)                        # repeated, but never answered: no resend, try again
    assert node.calls == [("update", 0, MS)] * 2
    assert pacer.answered_ns is None


def test_timer_pacer_computes_at_each_tick_only():
    node = FakeController()
    pacer = TimerPacer(node, 1e-3, MS // 2, wall_ns=lambda: 10 * MS)
    pacer.start()
    assert len(node.timers) == 1 and node.timers[0][0] == pytest.approx(1e-3)
    pacer.on_state(1)
    pacer.on_reference(1)
    assert node.calls == []
    node.now = 5
    pacer.tick()
    assert node.calls == [("update", 5, MS)]
    pacer.stop()
    assert node.timers == [None] and pacer.timer is None


def test_arrival_once_per_period_on_first_new_state_or_at_the_deadline():
    node = FakeController()
    pacer = ArrivalPacer(node, 1e-3, MS // 2, wall_ns=lambda: 0)
    pacer.start()
    node.now = 1
    pacer.on_state(100)                      # first new state of the period: computed at once
    pacer.on_state(200)                      # a second one in the same period: nothing
    assert node.calls == [("update", 1, MS)]
    pacer.tick()                             # the deadline of a period already answered: nothing
    assert node.calls == [("update", 1, MS)]
    node.now = 2
    pacer.on_state(200)                      # the same state again (not new): nothing
    pacer.tick()                             # no new state in this period: the deadline computes
    assert node.calls == [("update", 1, MS), ("update", 2, MS)]
    node.now = 3
    pacer.on_state(300)
    assert node.calls[-1] == ("update", 3, MS)


def test_arrival_waiting_controller_does_not_use_up_the_period():
    node = FakeController()
    pacer = ArrivalPacer(node, 1e-3, 0, wall_ns=lambda: 0)
    pacer.start()
    node.ready = False                       # update sent nothing (no reference yet)
    pacer.on_state(100)
    node.ready = True
    pacer.on_state(200)                      # so the next new state in the period still computes
    assert [c[0] for c in node.calls] == ["update", "update"]
    pacer.stop()
    assert pacer.done_in_period is False and node.timers == [None]
    pacer.on_state(300)                      # stopped: nothing
    assert len(node.calls) == 2


def test_state_trigger_once_per_new_state_timer_only_watches():
    node = FakeController()
    pacer = StatePacer(node, 2e-3, 0, wall_ns=lambda: 0)
    pacer.on_state(50)                       # not started: nothing
    pacer.start()
    node.now = 7
    pacer.on_state(100)
    pacer.on_state(100)                      # repeated: nothing
    pacer.on_state(200)
    pacer.tick()
    assert node.calls == [("update", 7, 2 * MS), ("update", 7, 2 * MS), ("watch", 7)]


class FakePlant(FakeController):
    """Records what a plant pacer asks of the plant."""

    def __init__(self):
        super().__init__()
        self.k, self.last_publish_wall, self.warnings = 0, 0.0, []
        self.done = type("F", (), {"value": False, "done": lambda s: s.value})()

    def begin(self, t0_ns):
        self.calls.append(("begin", t0_ns))

    def stamp_ns(self):
        return self.k * MS

    def step(self, tau):
        self.calls.append(("step", list(tau)))
        self.k += 1

    def republish(self):
        self.calls.append(("republish",))

    def on_own_pause(self, seconds):
        self.calls.append(("paused", seconds))

    def hold(self, stamp_ns, tau):
        self.calls.append(("hold", stamp_ns, list(tau)))

    def advance_periods(self, periods, t0_ns):
        self.calls.append(("advance", periods, t0_ns))

    def get_logger(self):
        plant = self

        class Logger:
            def warning(self, text, **kwargs):
                plant.warnings.append(text)
        return Logger()


def test_lockstep_plant_advances_on_the_answer_to_the_current_state():
    node = FakePlant()
    wall = [0.0]
    pacer = LockstepPlantPacer(node, 0.5, monotonic=lambda: wall[0])
    pacer.on_command(0, np.ones(2))          # before start: ignored
    assert node.calls == []
    pacer.start()
    assert node.calls == [("begin", 0)] and node.timers[0][0] == pytest.approx(0.125)
    pacer.on_command(0, np.ones(2))
    pacer.on_command(0, np.ones(2))          # the answer to a re-published t = 0: already applied
    assert node.calls[1:] == [("step", [1.0, 1.0])]
    pacer.on_command(MS, np.zeros(2))
    assert node.calls[-1] == ("step", [0.0, 0.0]) and node.k == 2
    node.done.value = True
    pacer.on_command(2 * MS, np.zeros(2))    # finished: nothing
    assert node.k == 2


def test_lockstep_plant_retries_after_retry_period_without_an_answer():
    node = FakePlant()
    wall = [10.0]
    pacer = LockstepPlantPacer(node, 0.5, monotonic=lambda: wall[0])
    pacer.start()
    node.last_publish_wall = 10.0
    wall[0] = 10.4
    pacer.check_retry()
    assert node.calls == [("begin", 0)]
    wall[0] = 10.5
    pacer.check_retry()
    assert node.calls[-1] == ("republish",)
    node.done.value = True
    wall[0] = 20.0
    pacer.check_retry()
    assert len(node.calls) == 2
    pacer.stop()
    assert node.timers == [None]


def test_lockstep_plant_tells_a_pause_of_its_own_process_apart_from_a_silent_controller():
    """SIGSTOP of the whole (one-process) run for 40 s: the plant, resumed, counted the pause as the
    controller's silence and failed a run that had lost nothing (issue 10 trial 6, N-10)."""
    node = FakePlant()
    wall = [10.0]
    pacer = LockstepPlantPacer(node, 0.5, monotonic=lambda: wall[0])
    pacer.start()
    node.last_publish_wall = 10.0
    for _ in range(8):                       # the checks on time (every 0.125 s), nobody answering
        wall[0] += 0.125
        pacer.check_retry()
    assert not any(c[0] == "paused" for c in node.calls) and node.calls[-1] == ("republish",)
    wall[0] += 40.0                          # the process stopped, then continued
    pacer.check_retry()
    assert node.calls[-2:] == [("paused", pytest.approx(40.0 - 0.125)), ("republish",)]
    wall[0] += 0.125 + 1.9                   # late, but within PAUSE_EXCUSED: a loaded machine, not a pause
    pacer.check_retry()
    assert node.calls[-1] == ("republish",) and sum(c[0] == "paused" for c in node.calls) == 1


def test_fixed_rate_ticks_integrate_the_periods_passed_with_bounded_catch_up():
    node = FakePlant()
    wall = [10 * MS + 300_000]
    pacer = make_plant_pacer(node, "realtime", 1e-3, 0.5, max_catch_up=20)
    assert isinstance(pacer, FixedRatePacer)
    pacer.wall_ns = lambda: wall[0]
    pacer.start()                            # the next instant on the 1 ms grid at least 0.2 ms ahead
    assert node.calls == [("begin", 11 * MS)] and pacer.t0_ns == 11 * MS
    wall[0] = 12 * MS + 50_000
    pacer.tick()
    pacer.tick()                             # a second tick in the same period: nothing to integrate
    assert node.calls[1:] == [("advance", 1, 11 * MS), ("advance", 0, 11 * MS)]
    wall[0] = 12 * MS + 5_000 * MS           # 5 s late: 20 periods integrated, the rest paused
    pacer.tick()
    assert node.calls[-1] == ("advance", 20, 4991 * MS)
    assert node.warnings == ["plant fell 5000 periods behind the wall clock; simulated time paused for 4980.0 ms"]
    wall[0] += MS
    pacer.tick()                             # back on the grid
    assert node.calls[-1][:2] == ("advance", 1) and len(node.warnings) == 1
    pacer.on_command(5, np.ones(1))
    assert node.calls[-1] == ("hold", 5, [1.0])


def test_lockstep_plant_factory():
    assert isinstance(make_plant_pacer(FakePlant(), "lockstep", 1e-3, 0.5, 20), LockstepPlantPacer)
