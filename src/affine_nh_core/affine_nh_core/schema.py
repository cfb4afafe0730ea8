"""The parameter schema (parameters.yaml): every configuration key and node parameter declared once.

RunConfig's, BridgeSettings' (mavlink.*) and VesselConfig's (vehicle.*) defaults and simple checks, the
ROS descriptors and docs/interfaces.md's table come from here. `python -m affine_nh_core.schema --markdown` prints that table, `--write docs/interfaces.md`
regenerates it in place.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError
from .inputs import abbreviate

SCHEMA_PATH = Path(__file__).with_name("parameters.yaml")
FIELDS = ("type", "unit", "description", "default", "range", "choices", "read_only", "reason")
OPTIONAL_FIELDS = ("message", "check", "also", "nodes")
TYPES = ("float", "int", "bool", "string", "float_list")
#: dotted parameters of a node that are not RunConfig keys: the vehicle bridge's (and the emulator's vehicle.*)
NODE_SECTIONS = ("mavlink", "vehicle")
TABLE_BEGIN = "<!-- BEGIN generated parameter table (python -m affine_nh_core.schema --markdown) -->"
TABLE_END = "<!-- END generated parameter table -->"


@dataclass(frozen=True)
class Range:
    """low < (or <=) value < (or <=) high; None: no bound on that side."""

    low: float | None
    low_open: bool
    high: float | None
    high_open: bool
    text: str

    def contains(self, value: float) -> bool:
        above = self.low is None or (value > self.low if self.low_open else value >= self.low)
        below = self.high is None or (value < self.high if self.high_open else value <= self.high)
        return above and below


def parse_range(text: str | None) -> Range | None:
    """'> 0.5', '>= 0' or '[0, 1]' (closed; 'inf' allowed) as a Range."""
    if text is None:
        return None
    if text.startswith("["):
        low, high = (float(v) for v in text.strip("[]").split(","))
        return Range(low, False, None if math.isinf(high) else high, False, text)
    op, bound = text.split()
    if op not in (">", ">="):
        raise ValueError(f"parameters.yaml: range {text!r}: expected '> X', '>= X' or '[A, B]'")
    return Range(float(bound), op == ">", None, False, text)


@dataclass(frozen=True)
class Entry:
    """One declared parameter."""

    name: str
    type: str
    unit: str
    description: Any          # str, or {node: str} for a node parameter
    default: Any
    range: Range | None
    choices: Any              # None, [str], or {plant.system value: [str]}
    read_only: bool
    reason: str | None
    message: str | None = None
    check: str | None = None
    also: str | None = None
    nodes: tuple[str, ...] = ()

    def error_text(self, value: Any = 0.0) -> str:
        """What the range check says before ', got VALUE' (the reason in parentheses); for an inf or nan
        `value` 'must be a finite number > 0' (inf is > 0: 'must be > 0, got inf' was no reason)."""
        text = self.message if self.message is not None else (
            f"must be {self.range.text}" + (f" ({self.reason})" if self.reason else ""))
        if isinstance(value, float) and not math.isfinite(value) and text.startswith("must be ") \
                and "finite" not in text:
            bound = text.removeprefix("must be ")
            text = f"must be a finite number {'in ' if bound[:1] in '[0123456789' else ''}{bound}"
        return text

    def check_value(self, value: Any, finite: bool = False, key: str | None = None) -> None:
        """Raise ConfigError (the schema's message, naming `key`, default the entry's name) if a scalar
        value is outside the range or choices; with `finite` an inf or nan number is refused too (with
        the range's message, or 'must be finite' without a range)."""
        if self.check == "code" or self.type == "float_list":
            return
        key = key or self.name
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        shown = value if number else abbreviate(value)
        if finite and number and not math.isfinite(value) and self.range is None:
            raise ConfigError(key, f"must be finite, got {shown}")
        if self.range is not None and number and not (self.range.contains(value) and
                                                      (math.isfinite(value) or not finite)):
            raise ConfigError(key, f"{self.error_text(value)}, got {shown}")
        if isinstance(self.choices, list) and self.also is None and value not in self.choices:
            text = self.message or f"must be one of {tuple(self.choices)}"
            raise ConfigError(key, f"{text}, got {shown}")

    def describe(self, node: str | None = None) -> str:
        """The description (of `node`'s declaration for a per-node one)."""
        if isinstance(self.description, dict):
            return self.description[node] if node in self.description else next(iter(self.description.values()))
        return self.description


def _entry(name: str, body: dict) -> Entry:
    missing = [f for f in FIELDS if f not in body]
    unknown = [f for f in body if f not in FIELDS + OPTIONAL_FIELDS]
    if missing or unknown or body["type"] not in TYPES:
        raise ValueError(f"parameters.yaml: {name}: missing {missing}, unknown {unknown}, type {body.get('type')!r}")
    values = dict(body, range=parse_range(body["range"]), nodes=tuple(body.get("nodes", ())))
    return Entry(name=name, **values)


@lru_cache(maxsize=None)
def load(path: str | None = None) -> dict[str, dict[str, Entry]]:
    """{section: {name: Entry}} from parameters.yaml: config, node and the NODE_SECTIONS."""
    data = yaml.safe_load(Path(path or SCHEMA_PATH).read_text())
    sections = {section: {k: _entry(k, v) for k, v in data[section].items()}
                for section in ("config", "node") + NODE_SECTIONS}
    for section in NODE_SECTIONS:
        for name, entry in sections[section].items():
            if not name.startswith(section + ".") or not entry.nodes:
                raise ValueError(f"parameters.yaml: {section}: {name}: expected {section}.NAME with nodes")
    return sections


def config_entries() -> dict[str, Entry]:
    """Every RunConfig key (dotted) -> Entry."""
    return load()["config"]


def node_entries() -> dict[str, Entry]:
    """Every undotted node parameter -> Entry."""
    return load()["node"]


def section_entries(section: str) -> dict[str, Entry]:
    """The dotted node parameters of one of NODE_SECTIONS (mavlink.url, ...) -> Entry."""
    return load()[section]


def node_section_entry(key: str) -> Entry | None:
    """The Entry of a dotted node parameter (mavlink.*, vehicle.*), None for any other name."""
    return load().get(key.split(".", 1)[0], {}).get(key) if key.split(".", 1)[0] in NODE_SECTIONS else None


def check(key: str, value: Any, name: str | None = None) -> None:
    """The schema's check of a mavlink.* or vehicle.* value (finite numbers only); the error names `name`."""
    section_entries(key.split(".", 1)[0])[key].check_value(value, finite=True, key=name)


def _any_entry(key: str) -> Entry:
    return node_section_entry(key) or config_entries()[key]


def default(key: str) -> Any:
    """The schema's default of a configuration key or a mavlink.*/vehicle.* one (a fresh list for a list)."""
    value = _any_entry(key).default
    return list(value) if isinstance(value, list) else value


def choices(key: str) -> tuple:
    """The choices of a configuration key (or a mavlink.*/vehicle.* one) as a tuple (a dict of tuples
    for per-system choices)."""
    c = _any_entry(key).choices
    return {k: tuple(v) for k, v in c.items()} if isinstance(c, dict) else tuple(c)


def check_config(flat: dict[str, Any]) -> None:
    """The simple checks (range, choices) of every key in `flat`, in the schema's order."""
    for key, entry in config_entries().items():
        if key in flat:
            entry.check_value(flat[key])


def dynamic_keys() -> tuple[str, ...]:
    """The configuration keys the controller applies at run time (read_only: false)."""
    return tuple(k for k, e in config_entries().items() if not e.read_only)


# ---- the table in docs/interfaces.md -----------------------------------------------------------
def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, dict):
        return "; ".join(f"{k}: {_cell(v)}" for k, v in value.items())
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list):
        return "[" + ", ".join(_cell(v) for v in value) + "]"
    if isinstance(value, str) and value == "":
        return "`''`"
    return str(value).replace("|", "\\|")


def _limits(entry: Entry) -> str:
    parts = [f"{entry.range.text}" + (" (each)" if entry.type == "float_list" else "")] if entry.range else []
    if entry.choices is not None:
        parts.append(_cell(entry.choices) + (f" or {entry.also}" if entry.also else ""))
    if entry.reason:
        parts.append(entry.reason)
    return "; ".join(parts).replace("|", "\\|")


def _default_cell(entry: Entry) -> str:
    d = entry.default
    if isinstance(d, dict) and set(d) == {"from"}:
        return f"`{d['from']}`"
    return _cell(d)


def markdown() -> str:
    """The generated parameter table (between TABLE_BEGIN and TABLE_END in docs/interfaces.md)."""
    rows = [TABLE_BEGIN, "", "| parameter | nodes | type | unit | default | range / choices; reason | run time | meaning |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    sections = [(config_entries(), "all"), (node_entries(), None)] + [(section_entries(s), None) for s in NODE_SECTIONS]
    for entries, every in sections:
        for name, e in entries.items():
            nodes = every or ", ".join(e.nodes)
            description = (_cell(e.description) if isinstance(e.description, dict) else _cell(e.description))
            rows.append(f"| `{name}` | {nodes} | {e.type} | {e.unit} | {_default_cell(e)} | {_limits(e)} | "
                        f"{'read-only' if e.read_only else 'dynamic'} | {description} |")
    return "\n".join(rows + ["", TABLE_END]) + "\n"


def replace_table(text: str) -> str:
    """`text` (docs/interfaces.md) with the part between TABLE_BEGIN and TABLE_END regenerated."""
    head, _, rest = text.partition(TABLE_BEGIN)
    _, found, tail = rest.partition(TABLE_END)
    if not found:
        raise ValueError(f"no {TABLE_BEGIN} ... {TABLE_END} markers")
    return head + markdown().rstrip("\n") + tail


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m affine_nh_core.schema", description=__doc__.splitlines()[0])
    parser.add_argument("--markdown", action="store_true", help="print the parameter table of docs/interfaces.md")
    parser.add_argument("--write", metavar="DOC", help="regenerate the table between the markers of DOC in place")
    args = parser.parse_args(argv)
    if args.write:
        doc = Path(args.write)
        try:
            doc.write_text(replace_table(doc.read_text()))
        except (OSError, ValueError) as exc:
            print(f"affine_nh_core.schema: error: --write {doc}: {exc}", file=sys.stderr)
            return 2
        return 0
    if not args.markdown:
        parser.print_usage(sys.stderr)
        return 2
    sys.stdout.write(markdown())
    return 0


if __name__ == "__main__":
    sys.exit(main())
