"""Pacers: when a node's step runs, kept out of the node (as ros2_control's controller manager keeps the loop).

A pacer owns the timers, the sleep to the wall-clock phase and the trigger rule; the node keeps
the law, the messages and the checks, and exposes only its step. start() creates the timers and
stop() removes them, so a managed node calls them from on_activate and on_deactivate.

The controller (make_controller_pacer) provides
    update(time_ns, period_ns) -> bool   one control period at time_ns; True when a command went out
    watch(time_ns)                        realtime, trigger state: the stale-input check alone
    resend()                              lockstep: publish the last command again
and tells its pacer on_state(stamp_ns) and on_reference(stamp_ns) for each good message.
The plant (make_plant_pacer) provides
    begin(t0_ns)                          publish the first state, at t = 0 = t0_ns
    step(tau)                             lockstep: advance one control period, publish t_{k+1}
    stamp_ns(), done, last_publish_wall   lockstep: the state awaiting its command, the end, the retry
    republish()                           lockstep: publish the current state again (nobody answered)
    on_own_pause(seconds)                 lockstep: its process did not run that long (stopped, starved)
    advance_periods(periods, t0_ns)       realtime: integrate that many plant periods
    hold(stamp_ns, tau)                   realtime: keep the command for the next periods
and tells its pacer on_command(stamp_ns, tau) for each good command.
"""
from __future__ import annotations

import time
from typing import Callable, Optional

from rclpy.node import Node

from .conversions import NS_PER_S
from .scheduling import sleep_until_phase


class _Timed:
    """A wall-clock timer of period_s, created by start() at phase_ns of the period and removed by stop()."""

    def __init__(self, node: Node, period_s: float, phase_ns: int = 0,
                 wall_ns: Callable[[], int] = time.time_ns):
        self.node, self.period_s, self.phase_ns, self.wall_ns = node, period_s, phase_ns, wall_ns
        self.period_ns = int(round(period_s * NS_PER_S))
        self.running = False            # stopped: arrivals are ignored and there is no timer
        self.timer = None

    def start(self) -> int:
        """Sleep to the next instant at phase_ns of the period, create the timer; return that instant (ns)."""
        t0_ns = sleep_until_phase(self.period_ns, self.phase_ns, clock_ns=self.wall_ns)
        self.timer = self.node.create_timer(self.period_s, self.tick)
        self.running = True
        return t0_ns

    def stop(self) -> None:
        self.running = False
        if self.timer is not None:
            self.node.destroy_timer(self.timer)
            self.timer = None

    def tick(self) -> None:
        raise NotImplementedError

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds


# ---- controller -------------------------------------------------------------------------------
class LockstepPacer:
    """Once per state stamp, as soon as the state and the reference of that stamp are there
    (update says whether they were); a re-published state that was answered gets the answer again."""

    def __init__(self, node: Node, period_ns: int):
        self.node, self.period_ns = node, period_ns
        self.running = False            # stopped: states and references are not answered
        self.state_ns: Optional[int] = None
        self.answered_ns: Optional[int] = None

    def start(self) -> None:
        self.running = True

    def stop(self) -> None:
        self.running = False

    def on_state(self, stamp_ns: int) -> None:
        repeated, self.state_ns = stamp_ns == self.state_ns, stamp_ns
        if not self.running:
            return
        if repeated and stamp_ns == self.answered_ns:
            self.node.resend()          # the plant re-published: answer again
        else:
            self._try()

    def on_reference(self, stamp_ns: int) -> None:
        if self.running:
            self._try()

    def _try(self) -> None:
        if self.state_ns is None or self.state_ns == self.answered_ns:
            return
        if self.node.update(self.state_ns, self.period_ns):
            self.answered_ns = self.state_ns


class TimerPacer(_Timed):
    """Realtime, trigger timer: one period at each tick of the timer, with the latest input."""

    def on_state(self, stamp_ns: int) -> None:
        pass

    def on_reference(self, stamp_ns: int) -> None:
        pass

    def tick(self) -> None:
        self.node.update(self.now_ns(), self.period_ns)


class ArrivalPacer(_Timed):
    """Realtime, trigger arrival: once per timer period, on the first new state in it, or at the
    tick (the deadline, with the latest state) when none came."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.state_ns: Optional[int] = None
        self.done_in_period = False     # this period's command is out

    def stop(self) -> None:
        super().stop()
        self.done_in_period = False

    def on_state(self, stamp_ns: int) -> None:
        repeated, self.state_ns = stamp_ns == self.state_ns, stamp_ns
        if self.running and not repeated and not self.done_in_period:
            self.done_in_period = self.node.update(self.now_ns(), self.period_ns)

    def on_reference(self, stamp_ns: int) -> None:
        pass

    def tick(self) -> None:
        if self.done_in_period:         # this period's command went out when its state arrived
            self.done_in_period = False
            return
        self.node.update(self.now_ns(), self.period_ns)


class StatePacer(_Timed):
    """Realtime, trigger state: once per new state (the telemetry sets the pace); the timer only
    watches for stale input."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.state_ns: Optional[int] = None

    def on_state(self, stamp_ns: int) -> None:
        repeated, self.state_ns = stamp_ns == self.state_ns, stamp_ns
        if self.running and not repeated:
            self.node.update(self.now_ns(), self.period_ns)

    def on_reference(self, stamp_ns: int) -> None:
        pass

    def tick(self) -> None:
        self.node.watch(self.now_ns())


CONTROLLER_PACERS = {"timer": TimerPacer, "arrival": ArrivalPacer, "state": StatePacer}


def make_controller_pacer(node: Node, mode: str, trigger: str, rate_hz: float, phase: float):
    """The controller's pacer: lockstep, or realtime at rate_hz with its timer at `phase` of the period."""
    period_ns = int(round(NS_PER_S / rate_hz))
    if mode == "lockstep":
        return LockstepPacer(node, period_ns)
    return CONTROLLER_PACERS[trigger](node, 1.0 / rate_hz, int(phase * period_ns))


# ---- plant ------------------------------------------------------------------------------------
class LockstepPlantPacer:
    """Simulated time: advance one period on the command that answers the current state; re-publish
    the state when nobody answered for retry_period (a message lost at start-up). A check that comes
    PAUSE_EXCUSED s late means this process itself did not run (SIGSTOP, starved): the node is told, so
    that time is not counted as the controller's silence."""
    PAUSE_EXCUSED = 2.0

    def __init__(self, node: Node, retry_period: float, monotonic: Callable[[], float] = time.monotonic):
        self.node, self.retry_period, self.monotonic = node, retry_period, monotonic
        self.running = False
        self.timer = None
        self.last_check = 0.0

    def start(self) -> None:
        self.running = True
        self.node.begin(0)
        self.last_check = self.monotonic()
        self.timer = self.node.create_timer(self.retry_period / 4.0, self.check_retry)

    def stop(self) -> None:
        self.running = False
        if self.timer is not None:
            self.node.destroy_timer(self.timer)
            self.timer = None

    def on_command(self, stamp_ns: int, tau) -> None:
        if not self.running or self.node.done.done() or stamp_ns != self.node.stamp_ns():
            return              # an answer to an earlier (re-published) state: already applied
        self.node.step(tau)

    def check_retry(self) -> None:
        if self.node.done.done():
            return
        now = self.monotonic()
        late = now - self.last_check - self.retry_period / 4.0
        self.last_check = now
        if late > self.PAUSE_EXCUSED:
            self.node.on_own_pause(late)
        if now - self.node.last_publish_wall >= self.retry_period:
            self.node.republish()


class FixedRatePacer(_Timed):
    """Wall clock: at each tick, integrate the plant periods the wall clock has passed since t0 on
    the period's grid; more than max_catch_up of them pause simulated time instead."""

    def __init__(self, node: Node, period_s: float, max_catch_up: int, wall_ns: Callable[[], int] = time.time_ns):
        super().__init__(node, period_s, 0, wall_ns)
        self.max_catch_up = max_catch_up
        self.t0_ns = 0
        self.periods = 0                # periods handed to the node

    def start(self) -> None:
        # the timer first: its ticks keep the phase of the instant it is created (publishing the
        # first state before it put the ticks, and so the states, 0.1-0.3 ms after the grid; the
        # controller at timer_phase 0.5 then often found last period's state the newest)
        self.t0_ns = super().start()    # samples on the wall-clock grid of the period
        self.periods = 0
        self.node.begin(self.t0_ns)

    def on_command(self, stamp_ns: int, tau) -> None:
        self.node.hold(stamp_ns, tau)

    def tick(self) -> None:
        periods = max(int((self.wall_ns() - self.t0_ns) // self.period_ns - self.periods), 0)
        if periods > self.max_catch_up:
            # the machine could not keep up: pause simulated time rather than jump without integrating
            skipped = periods - self.max_catch_up
            self.t0_ns += skipped * self.period_ns
            self.node.get_logger().warning(f"plant fell {periods} periods behind the wall clock; simulated time "
                                           f"paused for {skipped * self.period_ns / 1e6:.1f} ms",
                                           throttle_duration_sec=5.0)
            periods = self.max_catch_up
        self.periods += periods
        self.node.advance_periods(periods, self.t0_ns)


def make_plant_pacer(node: Node, mode: str, plant_period: float, retry_period: float, max_catch_up: int):
    """The plant's pacer: lockstep (advance on command, with retry) or realtime (fixed rate, bounded catch-up)."""
    if mode == "lockstep":
        return LockstepPlantPacer(node, retry_period)
    return FixedRatePacer(node, plant_period, max_catch_up)
