"""Populated affine_nh_msgs messages, a plain-data view of them, and the .msg files parsed.

Shared by the interface tests and by roundtrip_peer.py (the publisher and subscriber processes).
Every field gets a distinct, deterministic value chosen to expose a lossy or swapped transport:
extreme and subnormal doubles, inf, NaN, -0.0, the largest uint64, non-ASCII strings.
"""

from __future__ import annotations

import array
import math
import re
import struct
from pathlib import Path

MSG_DIR = Path(__file__).resolve().parents[2] / "src" / "affine_nh_msgs" / "msg"
MSG_TYPES = ("ConstrainedState", "Reference", "ControlInput", "ControllerStatus", "BridgeStatus",
             "RecorderStatus")
STATUS_CONSTANTS = ("STATUS_OK", "STATUS_WAITING", "STATUS_STALE_STATE", "STATUS_STALE_REFERENCE",
                    "STATUS_INVALID_INPUT", "STATUS_SINGULAR_INPUT_MATRIX")

_DOUBLES = (1.0 / 3.0, -2.5e-300, 1.7976931348623157e308, 5e-324, -0.0, math.pi, -7.25, 1e-9,
            math.inf, -math.inf, 12345.678901234567)


def msg_class(name: str):
    from affine_nh_msgs import msg
    return getattr(msg, name)


def _value(field: str, ftype: str, index: int):
    """A distinct value for field number `index` of type `ftype` (rosidl type string)."""
    if ftype == "std_msgs/Header":
        from builtin_interfaces.msg import Time
        from std_msgs.msg import Header
        return Header(stamp=Time(sec=1_700_000_000 + index, nanosec=123_456_789 + index),
                      frame_id=f"world/{field}")
    if ftype == "builtin_interfaces/Time":
        from builtin_interfaces.msg import Time
        return Time(sec=2_000_000_000 + index, nanosec=999_999_999 - index)
    if ftype == "sequence<builtin_interfaces/Time>":
        from builtin_interfaces.msg import Time
        return [Time(sec=k, nanosec=999_999_999 - index - k) for k in range(1 + index % 3)]
    if ftype == "double":
        return _DOUBLES[index % len(_DOUBLES)] * (index + 1)
    if ftype == "sequence<double>":
        n = 1 + index % 5
        values = [_DOUBLES[(index + k) % len(_DOUBLES)] + 0.001 * k for k in range(n)]
        if index % 3 == 0:
            values.append(math.nan)
        return array.array("d", values)
    if ftype == "uint64":
        return 2**64 - 1 - index
    if ftype == "sequence<uint64>":
        return array.array("Q", [0, 2**64 - 1, index, 10**15 + index])
    if ftype == "uint8":
        return 200 + index
    if ftype == "boolean":
        return True  # the default is False
    if ftype == "string":
        return f"{field}: µ λ θ̂ ✓ #{index} \"quoted\", tab\tend"
    if ftype == "sequence<string>":
        return ["/affine_nh/state", "/affine_nh/controller_status", f"ü/{field}/{index}", ""]
    raise NotImplementedError(f"no sample value for {field}: {ftype}")


def populated(name: str, **overrides):
    """A message of type `name` with every field set (see module docstring)."""
    cls = msg_class(name)
    msg = cls(check_fields=True)
    for index, (field, ftype) in enumerate(cls.get_fields_and_field_types().items()):
        setattr(msg, field, overrides[field] if field in overrides else _value(field, ftype, index))
    return msg


def populated_set() -> dict[str, object]:
    """The messages of a round trip, keyed: one of each type, and one ControllerStatus per status code."""
    cls = msg_class("ControllerStatus")
    messages = {name: populated(name) for name in MSG_TYPES if name != "ControllerStatus"}
    for const in STATUS_CONSTANTS:
        messages[f"ControllerStatus.{const}"] = populated(
            "ControllerStatus", status=getattr(cls, const), detail=f"{const}: détail ✓")
    return messages


def to_plain(value):
    """Messages -> dicts, arrays -> lists, recursively (JSON-serialisable, NaN included)."""
    if hasattr(value, "get_fields_and_field_types"):
        return {f: to_plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, (array.array, list, tuple)):
        return [to_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays (fixed-size fields)
        return to_plain(value.tolist())
    return value


def differences(expected, actual, where: str = "") -> list[str]:
    """Where two plain values differ; doubles compare bit for bit (NaN == NaN, -0.0 != 0.0)."""
    if isinstance(expected, dict) and isinstance(actual, dict):
        out = []
        if list(expected) != list(actual):
            out.append(f"{where}: fields {list(actual)} != {list(expected)}")
        for key in expected:
            if key in actual:
                out += differences(expected[key], actual[key], f"{where}.{key}" if where else key)
        return out
    if isinstance(expected, list) and isinstance(actual, list):
        if len(expected) != len(actual):
            return [f"{where}: length {len(actual)} != {len(expected)} ({actual!r} vs {expected!r})"]
        out = []
        for i, (e, a) in enumerate(zip(expected, actual)):
            out += differences(e, a, f"{where}[{i}]")
        return out
    if isinstance(expected, float) and isinstance(actual, float):
        same = struct.pack("<d", expected) == struct.pack("<d", actual) or (
            math.isnan(expected) and math.isnan(actual))
        return [] if same else [f"{where}: {actual!r} != {expected!r}"]
    if type(expected) is not type(actual) or expected != actual:
        return [f"{where}: {actual!r} ({type(actual).__name__}) != {expected!r} ({type(expected).__name__})"]
    return []


_MSG_TYPE_NAMES = {"float64": "double", "float32": "float", "bool": "boolean", "byte": "octet",
                   "char": "uint8"}


def parse_msg_file(name: str) -> tuple[dict[str, str], dict[str, tuple[str, str]]]:
    """(fields {name: rosidl type string}, constants {NAME: (type, value)}) of msg/<name>.msg."""
    fields: dict[str, str] = {}
    constants: dict[str, tuple[str, str]] = {}
    for raw in (MSG_DIR / f"{name}.msg").read_text(encoding="utf-8").splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        match = re.fullmatch(r"([\w/]+)(\[\])?\s+(\w+)\s*(=\s*(.+))?", line)
        assert match, f"{name}.msg: cannot parse line {raw!r}"
        base, is_array, fname, _, const_value = match.groups()
        base = _MSG_TYPE_NAMES.get(base, base)
        ftype = f"sequence<{base}>" if is_array else base
        if const_value is not None:
            constants[fname] = (ftype, const_value.strip())
        else:
            fields[fname] = ftype
    return fields, constants
