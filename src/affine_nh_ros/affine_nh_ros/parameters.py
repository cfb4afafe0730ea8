"""ROS parameters <-> affine_nh_core RunConfig, shared by every node of the suite.

Each key of `RunConfig.to_flat_dict()` becomes one ROS parameter with the same dotted name
(`plant.m`, `controller.alpha1`, `run.control_rate_hz`, ...). The YAML named by the
`config_file` parameter (default: the core's config/paper.yaml) gives the defaults;
`--ros-args -p KEY:=VALUE` and `--params-file` override them. The assembled dictionary is
validated by `RunConfig.from_flat_dict`, whose errors name the key.
"""
from __future__ import annotations

import difflib
import math
import os
import re
from pathlib import Path
from typing import Any, Iterable

from affine_nh_core import schema
from affine_nh_core.config import SECTIONS, RunConfig, load_config
from affine_nh_core.errors import ConfigError
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter


class StartupError(Exception):
    """A node cannot start: the message names the parameter (or resource) at fault."""


_INF = math.inf


def _info(entry: schema.Entry) -> tuple[str, float | None, float | None]:
    """(description, low, high) of a configuration key from the schema; a float key's range only."""
    text = (f"{entry.unit}, " if entry.unit else "") + entry.describe()
    if entry.range is not None:
        text += f"; {entry.range.text}" + (f" ({entry.reason})" if entry.reason else "")
    if not entry.read_only:
        text += "; changeable at run time"
    if entry.range is None or entry.type != "float":
        return text, None, None
    return text, entry.range.low, _INF if entry.range.high is None else entry.range.high


# What each key means, and the range the core's validation enforces, from affine_nh_core's
# parameters.yaml (an open bound at the lower end is shown as the closed FloatingPointRange nearest
# to it; the core rejects the bound itself).
KEY_INFO: dict[str, tuple[str, float | None, float | None]] = {
    key: _info(entry) for key, entry in schema.config_entries().items()}

_PLANT, _CONTROLLER, _TRAJECTORY, _BRIDGE = "plant_node", "controller_node", "trajectory_node", "vehicle_bridge"
_EVERY_NODE = (_PLANT, _CONTROLLER, _TRAJECTORY, _BRIDGE)
#: Every undotted (node-specific) parameter of the suite's nodes, and the nodes that declare it (the
#: `node` section of affine_nh_core's parameters.yaml). The one list that `scripts/run_sim.sh --set` and
#: `replay.sh --controller --set` are checked against; declare_node_parameter refuses a name (or a
#: node) missing here, so it cannot fall behind the nodes.
NODE_PARAMETERS: dict[str, tuple[str, ...]] = {name: entry.nodes for name, entry in schema.node_entries().items()}
#: dotted node parameters (the vehicle bridge's mavlink.* and vehicle.*, parameters.yaml's sections of
#: those names): their keys are checked like the undotted ones, their values by that node at start-up
NODE_PARAMETER_SECTIONS = schema.NODE_SECTIONS


def node_role(node: Node) -> str:
    """Which node of the suite this is (its class's NODE_NAME), whatever name it was constructed with."""
    return getattr(node, "NODE_NAME", None) or node.get_name()


def require_registered(node: Node, name: str) -> None:
    """A suite node's undotted (or mavlink.*, vehicle.*) parameter must be listed for it in parameters.yaml
    (a programming error otherwise)."""
    role = node_role(node)
    if role not in _EVERY_NODE:
        return      # a node outside the suite
    section_entry = schema.node_section_entry(name)
    if section_entry is not None:
        if role not in section_entry.nodes:
            raise StartupError(f"parameter {name}: not listed for {role} in affine_nh_core/parameters.yaml")
        return
    if "." in name:
        return      # a configuration key
    if role not in NODE_PARAMETERS.get(name, ()):
        raise StartupError(f"parameter {name}: not listed for {role} in "
                           "affine_nh_ros.parameters.NODE_PARAMETERS (add it there)")


def check_parameter_key(key: str, nodes: Iterable[str] = _EVERY_NODE) -> str | None:
    """Why `--set KEY=...` names no parameter of `nodes` (with the nearest valid names), or None.

    Undotted keys must be node parameters of `nodes`; a dotted key in a configuration section whose
    last part is a node parameter (controller.trigger) is pointed at that parameter. Other dotted keys
    are left to the core's configuration check (which names the keys of the section).
    """
    nodes = tuple(nodes)
    own = sorted(name for name, declared in NODE_PARAMETERS.items() if set(declared) & set(nodes))
    head, _, leaf = key.rpartition(".")
    if head.split(".", 1)[0] in NODE_PARAMETER_SECTIONS:
        return _check_section_key(key, nodes)
    if head:
        if head.split(".", 1)[0] in SECTIONS and leaf in own and key not in schema.config_entries():
            return (f"{key} is not a configuration key; {leaf} is a parameter of "
                    f"{', '.join(n for n in NODE_PARAMETERS[leaf] if n in nodes)}: --set {leaf}=VALUE")
        return None
    if key in own:
        return None
    config_keys = sorted(schema.config_entries())
    by_leaf: dict[str, list[str]] = {}
    for dotted in config_keys:
        by_leaf.setdefault(dotted.rsplit(".", 1)[1], []).append(dotted)
    close = difflib.get_close_matches(key, own + sorted(by_leaf), n=3, cutoff=0.6)
    nearest = []
    for name in close:
        nearest += [name] if name in own else by_leaf[name]
    hint = (f"did you mean {' or '.join(nearest)}?" if nearest else f"node parameters: {', '.join(own)}")
    return (f"no node of the run ({', '.join(nodes)}) has a parameter '{key}'; {hint} "
            "(configuration keys are section.key, e.g. controller.ks)")


def _check_section_key(key: str, nodes: tuple[str, ...]) -> str | None:
    """check_parameter_key for a mavlink.* or vehicle.* key: declared in parameters.yaml for a node of the run."""
    section = key.split(".", 1)[0]
    entry = schema.node_section_entry(key)
    if entry is None:
        leaves = [name.split(".", 1)[1] for name in schema.section_entries(section)]
        close = difflib.get_close_matches(key.split(".", 1)[1], leaves, n=3, cutoff=0.6)
        hint = (f"did you mean {' or '.join(f'{section}.{leaf}' for leaf in close)}?" if close
                else f"{section} parameters: {', '.join(leaves)}")
        return f"no node has a parameter '{key}'; {hint}"
    if not set(entry.nodes) & set(nodes):
        return (f"no node of the run ({', '.join(nodes)}) has a parameter '{key}'; it is a parameter of "
                f"{', '.join(entry.nodes)}")
    return None


_TRUE = ("y", "Y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON")
_FALSE = ("n", "N", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF")
_INT = re.compile(r"[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
_SPECIAL_FLOATS = {".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan, ".inf": math.inf, ".Inf": math.inf,
                   ".INF": math.inf, "-.inf": -math.inf, "-.Inf": -math.inf, "-.INF": -math.inf}


def ros_value(text: str) -> Any:
    """The value `-p NAME:=TEXT` gives a node, as rcl's YAML value parser types a plain scalar: bool words,
    then an integer (C strtol, base 0), then a float (strtod: nan and inf too), else the string."""
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    if _INT.fullmatch(text):
        value = int(text, 8) if re.fullmatch(r"[+-]?0[0-7]+", text) else int(text, 0)
        if -2**63 <= value < 2**63:
            return value
    if text in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[text]
    if "_" not in text:
        try:
            value = float(text)
        except ValueError:
            return text
        if math.isfinite(value) or re.search(r"inf|nan", text, re.IGNORECASE):
            return value        # (a finite text that overflows is an ERANGE for strtod: a string)
    return text


def value_problem(name: str, value: Any) -> str | None:
    """Why `value` is no valid value of the node parameter `name` in parameters.yaml (its type, a finite
    number, its range, its choices), in the words the node uses at start-up; None if valid or not listed."""
    entry = _schema_entry(name)
    if entry is None or entry.check == "code" or entry.type == "float_list":
        return None
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if entry.type == "bool" and not isinstance(value, bool):
        return f"must be true or false, got {value!r}"
    if entry.type == "int" and not (number and isinstance(value, int)):
        return f"must be an integer, got {value!r}"
    if entry.type == "float" and not number:
        return f"must be a number, got {value!r}"
    if "." in name or entry.message is not None:       # mavlink.*, vehicle.*: the bridge's own check and words
        try:
            entry.check_value(value, finite=True)
        except ConfigError as exc:
            return str(exc).split(": ", 1)[1]
        return None
    if entry.type == "float" and (not math.isfinite(value) or (entry.range and not entry.range.contains(value))):
        bound = f" {'in ' if entry.range.text.startswith('[') else ''}{entry.range.text}" if entry.range else ""
        return f"must be a finite number{bound}, got {value!r}"
    if entry.type == "int" and entry.range is not None and not entry.range.contains(value):
        return f"must be an integer in {entry.range.text}, got {value!r}"
    if isinstance(entry.choices, list) and value not in entry.choices:
        return f"must be one of {', '.join(entry.choices)}, got {value!r}"
    return None


def check_parameter_value(key: str, text: str) -> str | None:
    """Why `--set KEY=TEXT` gives a node parameter of parameters.yaml an invalid value (checked before any
    node starts, as the node would at start-up), or None."""
    problem = value_problem(key, ros_value(text))
    return f"parameter {key}: {problem}" if problem else None


def default_config_path() -> str | None:
    """The repository's config/paper.yaml: under $AFFINE_NH_ROOT (set by scripts/env.sh), or next to
    the sources of this package (symlink install). None: the core's built-in defaults, which are
    the same Section 4 values."""
    candidates = []
    if os.environ.get("AFFINE_NH_ROOT"):
        candidates.append(Path(os.environ["AFFINE_NH_ROOT"]) / "config" / "paper.yaml")
    here = Path(__file__).resolve()
    candidates += [parent / "config" / "paper.yaml" for parent in here.parents]
    for path in candidates:
        if path.is_file():
            return str(path)
    return None


def _descriptor(key: str, default: Any, read_only: bool) -> ParameterDescriptor:
    text, low, high = KEY_INFO.get(key, (f"configuration key {key} (see affine_nh_core/parameters.yaml)", None, None))
    descriptor = ParameterDescriptor(
        name=key,
        description=text,
        read_only=read_only,
        # ints where floats are meant (-p controller.ks:=2) are accepted and converted; the
        # core's validation decides what a value may be.
        dynamic_typing=True,
    )
    if low is not None and isinstance(default, float):
        descriptor.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    return descriptor


def coerce_like(default: Any, value: Any, key: str) -> Any:
    """Convert a ROS parameter value to the type of the YAML default (int -> float, tuple -> list)."""
    if value is None:
        return default
    if isinstance(default, bool) or default is None:
        return value
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(default, (list, tuple)):
        if isinstance(value, (bytes, bytearray)):
            value = list(value)
        if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
            items = list(value.tolist() if hasattr(value, "tolist") else value)
            if default and all(isinstance(v, float) for v in default):
                return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in items]
            return items
    return value


def _ros_value(value: Any) -> Any:
    """A YAML value as something a ROS parameter can hold."""
    if isinstance(value, tuple):
        return list(value)
    numbers = isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if value and numbers:
        # a mixed [1, 0.5] list would be rejected by rclpy: make it all floats
        if any(isinstance(v, float) for v in value):
            return [float(v) for v in value]
    return value


def _schema_entry(name: str) -> schema.Entry | None:
    """The parameters.yaml entry of a node parameter (undotted, or mavlink.*, vehicle.*), else None."""
    return schema.node_entries().get(name) or schema.node_section_entry(name)


def _from_schema(node: Node, name: str, given: dict[str, Any]) -> dict[str, Any]:
    """default, description, low, high, choices of a node parameter from parameters.yaml. What the caller
    gives as well must agree with it (a programming error otherwise, like a name missing there); a
    default that is another value's ({from: KEY}), or a vehicle.* one (the vehicle_config file's), is the
    caller's."""
    entry, node_name = _schema_entry(name), node_role(node)
    rng, default = entry.range, entry.default
    if "." in name and given["default"] is not None:
        default = given["default"]
    elif isinstance(default, dict) and "from" in default:
        if given["default"] is None:
            raise StartupError(f"parameter {name}: its default is {default['from']}'s value: pass it")
        default = given["default"]
    elif isinstance(default, dict):
        default = default[node_name]
    wanted = {"default": default, "description": entry.describe(node_name),
              "low": None if rng is None else rng.low, "high": None if rng is None else rng.high,
              "choices": None if entry.choices is None else tuple(entry.choices)}
    for field_name, value in given.items():
        if value is not None and value != wanted[field_name]:
            raise StartupError(f"parameter {name}: {field_name} {value!r} of {node_name} disagrees with "
                               f"affine_nh_core/parameters.yaml ({wanted[field_name]!r}): change it there")
    return wanted


def declare_node_parameter(node: Node, name: str, default: Any = None, description: str | None = None,
                           low: float | None = None, high: float | None = None,
                           read_only: bool = True, choices: Iterable[str] | None = None) -> Any:
    """Declare a node-specific parameter with a descriptor, check its range or choices, return its value.

    A parameter of parameters.yaml's `node` section takes its default (unless it is another value's),
    description, range and choices from there (mavlink.* and vehicle.* too); others give them here."""
    require_registered(node, name)
    if _schema_entry(name) is not None:
        spec = _from_schema(node, name, {"default": default, "description": description, "low": low, "high": high,
                                         "choices": None if choices is None else tuple(choices)})
        default, description, low, high, choices = (spec[k] for k in ("default", "description", "low", "high",
                                                                      "choices"))
    descriptor = ParameterDescriptor(name=name, description=description, read_only=read_only,
                                     dynamic_typing=isinstance(default, float))
    if low is not None and isinstance(default, float):
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=low, to_value=_INF if high is None else high, step=0.0)]
    elif low is not None and isinstance(default, int) and not isinstance(default, bool):
        descriptor.integer_range = [IntegerRange(
            from_value=int(low), to_value=2**63 - 1 if high is None else int(high), step=1)]
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except (InvalidParameterTypeException, InvalidParameterValueException, TypeError) as exc:
        raise StartupError(_rejected(node, name, exc)) from exc
    value = coerce_like(default, value, name)
    problem = value_problem(name, value) if "." not in name else None    # the words of run_sim.sh's check
    if problem:
        raise StartupError(f"parameter {name}: {problem}")
    if isinstance(default, float):
        if not isinstance(value, float) or not math.isfinite(value):
            raise StartupError(f"parameter {name}: must be a finite number, got {value!r}")
        if low is not None and not (value >= low and (high is None or value <= high)):
            upper = high if high is not None else "inf"
            raise StartupError(f"parameter {name}: must be in [{low}, {upper}], got {value!r}")
    if choices is not None and value not in tuple(choices):
        raise StartupError(f"parameter {name}: must be one of {', '.join(choices)}, got {value!r}")
    return value


def _rejected(node: Node, name: str, exc: Exception) -> str:
    """Why an override of a parameter of parameters.yaml was refused, in the schema's words (rclpy's range
    check only says 'out of range'); rclpy's message for any other parameter."""
    entry = schema.node_section_entry(name)
    override = getattr(node, "_parameter_overrides", {}).get(name)
    problem = value_problem(name, override.value) if override is not None and entry is None else None
    if problem:
        return f"parameter {name}: {problem}"
    if entry is not None and override is not None:
        try:
            entry.check_value(override.value, finite=True)
        except ConfigError as reason:
            return f"parameter {reason}"
    return f"parameter {name}: {exc}"


class ConfigParameters:
    """The RunConfig of a node, declared as one ROS parameter per flat key.

    `writable` lists the keys that may change at run time (the controller's gains); every other
    key is read-only after start-up (changing the plant or the rate means restarting the run).
    """

    def __init__(self, node: Node, writable: Iterable[str] = ()):
        self.node = node
        self.writable = frozenset(writable)
        self.config_file = declare_node_parameter(node, "config_file")
        self.scenario = declare_node_parameter(node, "scenario")
        path = self.config_file or (None if self.scenario else default_config_path())
        self.config_path = path
        try:
            base = load_config(path, scenario=self.scenario or None)
        except ConfigError as exc:
            raise StartupError(f"parameter config_file ({path}): {exc}") from exc
        self.defaults: dict[str, Any] = base.to_flat_dict()
        self._reject_unknown_keys()
        for key, default in self.defaults.items():
            try:
                node.declare_parameter(key, _ros_value(default), _descriptor(key, default, key not in self.writable))
            except (InvalidParameterTypeException, InvalidParameterValueException, TypeError) as exc:
                raise StartupError(self._explain(key, exc)) from exc
        try:
            self.config: RunConfig = RunConfig.from_flat_dict(self.flat_values(), scenario=base.scenario)
        except ConfigError as exc:
            raise StartupError(f"parameter {exc}") from exc

    def _reject_unknown_keys(self) -> None:
        """A -p / --params-file key in a configuration section that the core does not know (a typo such
        as controller.kss) would be silently ignored by ROS: stop with the core's message instead."""
        for name, override in getattr(self.node, "_parameter_overrides", {}).items():
            if name.split(".", 1)[0] in SECTIONS and name not in self.defaults:
                try:
                    RunConfig.from_flat_dict({name: override.value})
                except ConfigError as exc:
                    raise StartupError(f"parameter {exc}") from exc

    def _explain(self, key: str, exc: Exception) -> str:
        """The core's reason for rejecting an override (rclpy's range check only says 'out of range')."""
        override = getattr(self.node, "_parameter_overrides", {}).get(key)
        if override is not None:
            values = dict(self.defaults)
            values[key] = coerce_like(self.defaults[key], override.value, key)
            try:
                RunConfig.from_flat_dict(values)
            except ConfigError as core_exc:
                return f"parameter {core_exc}"
            except Exception:  # noqa: BLE001 - fall back to rclpy's message
                pass
            return f"parameter {key}: {override.value!r} rejected: {exc}"
        return f"parameter {key}: {exc}"

    def flat_values(self, changes: dict[str, Any] | None = None) -> dict[str, Any]:
        """The flat configuration as the node's parameters hold it, with `changes` applied on top."""
        values = {}
        for key, default in self.defaults.items():
            if changes is not None and key in changes:
                value = changes[key]
            else:
                value = self.node.get_parameter(key).value
            values[key] = coerce_like(default, value, key)
        return values

    def candidate(self, parameters: list[Parameter]) -> RunConfig:
        """The RunConfig that the given parameter changes would produce (raises ConfigError naming the key)."""
        changes = {p.name: p.value for p in parameters if p.name in self.defaults}
        return RunConfig.from_flat_dict(self.flat_values(changes), scenario=self.config.scenario)
