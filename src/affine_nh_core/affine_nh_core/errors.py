"""Exceptions of affine_nh_core: every rejection names the quantity and the offending value."""

import os
import sys


def closed_stdout_exit() -> int:
    """stdout was closed by its reader (`| head`): not an error; silence later writes, exit 141 as `yes | head` does.

    The Python-docs way: dup devnull over stdout so the flush at interpreter exit cannot raise again.
    """
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return 141


class AffineNHError(Exception):
    """Base class of every error raised by affine_nh_core."""


class InvalidInputError(AffineNHError, ValueError):
    """A NaN/inf value, a wrong array length or an inconsistent input (message names the quantity and value)."""


class SingularInputMatrixError(AffineNHError):
    """S(q)^T B(q) cannot be inverted safely at this q (message names q and the condition number)."""

    def __init__(self, message: str, q=None, condition_number: float = float("inf")):
        super().__init__(message)
        self.q = None if q is None else [float(v) for v in q]
        self.condition_number = float(condition_number)


class ConfigError(AffineNHError, ValueError):
    """A configuration key is unknown, missing or out of range (message starts with the dotted key)."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key = key


class SimulationDivergedError(AffineNHError):
    """The plant state became non-finite during integration (the step is not committed)."""


def format_vector(values) -> str:
    """Short printable form of a vector for error messages."""
    try:
        return "[" + ", ".join(f"{float(v):.6g}" for v in values) + "]"
    except (TypeError, ValueError):
        return repr(values)


class SystemFileError(ConfigError):
    """A system file (plant.system: file:PATH) cannot be used: names the file and the entry at fault."""

    def __init__(self, path, entry: str, message: str):
        super().__init__(f"{path}: {entry}", message)
        self.path, self.entry = str(path), entry
