"""Ignoring SIGINT and SIGTERM for the rest of a process that has done (or given up) its work.

A Python handler that does nothing is not enough: rclpy.shutdown() puts back, for a moment, the
disposition rclpy found (SIG_DFL) even when it installed no handler, and the interpreter's
finalisation resets every Python handler to SIG_DFL before modules and DDS are torn down, so a
late signal ended such a process by that signal (-15) instead of with its status.
"""
from __future__ import annotations

import ctypes
import signal
from typing import Iterable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def ignore_from_now(signals: Iterable[int] = STOP_SIGNALS) -> None:
    """SIG_IGN for `signals` until the process ends; then shut rclpy down with uninstall_handlers=False.

    First in the C library, so that no signal is caught from here on (one caught but not yet handled
    when Python's handler became SIG_IGN is reported as 'Signal 15 ignored due to race condition'),
    then in Python's table (which runs a pending handler first): finalisation keeps a Python SIG_IGN.
    """
    signals = [int(sig) for sig in signals]
    libc = ctypes.CDLL(None, use_errno=True)
    libc.signal.restype = ctypes.c_void_p
    libc.signal.argtypes = (ctypes.c_int, ctypes.c_void_p)
    for sig in signals:
        libc.signal(sig, ctypes.c_void_p(1))          # SIG_IGN
    for sig in signals:
        signal.signal(sig, signal.SIG_IGN)
