"""What the suite's command lines share: up-front checks of numeric options and a quiet Ctrl-C/SIGTERM.

A bad option is one argparse error naming it (exit 2) before anything runs; a signal ends the command
through its finally blocks (which stop what it started) with one line and 130/143, never a traceback.
"""
from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
from typing import Iterator


def require_count(parser: argparse.ArgumentParser, option: str, value: int | None, minimum: int = 1) -> None:
    """parser.error (exit 2) unless value (None: not given) is an integer >= minimum."""
    if value is not None and value < minimum:
        parser.error(f"{option} must be an integer >= {minimum}, got {value}")


def require_seconds(parser: argparse.ArgumentParser, option: str, value: float | None) -> None:
    """parser.error (exit 2) unless value (None: not given) is a finite number of seconds > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        what = "a positive" if math.isfinite(value) else "a finite"   # (inf is positive: no reason given)
        parser.error(f"{option} must be {what} number of seconds{'' if math.isfinite(value) else ' > 0'}, got {value!r}")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is, like Ctrl-C's KeyboardInterrupt (so the same finally blocks run)."""


def _raise_terminated(_signum, _frame) -> None:
    raise Terminated()


def raise_on_sigterm() -> None:
    """From now on SIGTERM raises Terminated in the main thread (Python's default would end the process at
    once, leaving behind the processes it started in their own sessions)."""
    signal.signal(signal.SIGTERM, _raise_terminated)


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT/SIGTERM that come inside the block reach their handler only at its end, so a block that stops
    the processes a command started runs to its end (a signal raised inside its wait left the rest running)."""
    held: list[int] = []
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    previous = {sig: handler for sig, handler in previous.items() if callable(handler)}   # ignored stays so
    for sig in previous:
        signal.signal(sig, lambda signum, _frame: held.append(signum))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if held:                         # the block ended normally: the first signal held now raises
        previous[held[0]](held[0], None)


def interrupted(prog: str, exc: KeyboardInterrupt, detail: str = "nothing measured is reported") -> int:
    """Say on stderr which signal ended `prog`; returns its exit status (143 SIGTERM, 130 Ctrl-C)."""
    name = "SIGTERM" if isinstance(exc, Terminated) else "SIGINT"
    print(f"{prog}: interrupted ({name}); {detail}", file=sys.stderr, flush=True)
    return 143 if name == "SIGTERM" else 130
