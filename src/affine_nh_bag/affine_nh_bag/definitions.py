"""Complete ROS 2 message definitions (``ros2msg`` text) and type hashes, from the installed .msg files.

One place for the schema text that every bag of ours carries. It is built exactly as rosbag2's
``LocalMessageDefinitionSource`` builds it (Jazzy): the root .msg text first, then, for every
dependency not yet seen (sorted, depth first), a line of 80 ``=``, a line ``MSG: <type as written
in the field>`` and that type's text. No rclpy needed: the .msg files are looked up in the ament
index (``AMENT_PREFIX_PATH``), then in this repository's colcon install and sources, then in the
Python prefix.
"""

from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

DELIMITER = '=' * 80 + '\n'

# rosbag2_cpp/src/rosbag2_cpp/message_definitions/local_message_definition_source.cpp
_PACKAGE_TYPENAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$')
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})

_REPO_ROOT = Path(__file__).resolve().parents[3]


class DefinitionNotFoundError(LookupError):
    """No .msg file for a message type in any searched location."""


def normalize_type(type_name: str) -> str:
    """'std_msgs/Header' or 'std_msgs/msg/Header' -> 'std_msgs/msg/Header'."""
    match = _PACKAGE_TYPENAME.match(type_name)
    if not match:
        raise DefinitionNotFoundError(f'message type name {type_name!r} is not of the form pkg/msg/Type')
    return f'{match.group(1)}/msg/{match.group(2)}'


def _share_dirs(package: str) -> list[Path]:
    dirs = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share' / package)
    dirs.append(_REPO_ROOT / 'ros2_ws' / 'install' / package / 'share' / package)
    dirs.append(_REPO_ROOT / 'src' / package)          # our interface package, unbuilt
    dirs.append(Path(sys.prefix) / 'share' / package)  # the venv with the ROS wheels
    return dirs


@lru_cache(maxsize=None)
def _find_file(type_name: str, extension: str) -> Path | None:
    package, _, name = normalize_type(type_name).split('/')
    for share in _share_dirs(package):
        candidate = share / 'msg' / f'{name}{extension}'
        if candidate.is_file():
            return candidate
    return None


@lru_cache(maxsize=None)
def _msg_text(type_name: str) -> str:
    path = _find_file(type_name, '.msg')
    if path is None:
        package = type_name.split('/')[0]
        raise DefinitionNotFoundError(
            f'no .msg file for {type_name} (looked in share/{package}/msg of AMENT_PREFIX_PATH, '
            f'{_REPO_ROOT / "ros2_ws" / "install"}, {_REPO_ROOT / "src"} and {sys.prefix}/share)')
    return path.read_text()


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


@lru_cache(maxsize=None)
def full_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of a message type, as rosbag2 writes it into MCAP schemas."""
    root = normalize_type(type_name)
    seen: set[str] = set()

    def append_recursive(name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionNotFoundError(f'message definition of {root} nests too deeply')
        text = _msg_text(normalize_type(name))
        result = text
        for dep in _dependencies(text, name.split('/')[0]):
            if normalize_type(dep) not in seen:
                seen.add(normalize_type(dep))
                result += '\n' + DELIMITER + f'MSG: {dep}\n' + append_recursive(dep, depth - 1)
        return result

    return append_recursive(root, 50)


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """RIHS01 type description hash from rosidl's generated JSON, or '' when not installed."""
    path = _find_file(type_name, '.json')
    if path is None:
        return ''
    try:
        hashes = json.loads(path.read_text()).get('type_hashes', [])
    except (OSError, ValueError):
        return ''
    root = normalize_type(type_name)
    for entry in hashes:
        if entry.get('type_name') == root:
            return entry.get('hash_string', '')
    return ''


def starts_with_stamp(type_name: str) -> bool:
    """True when the message's first field is a std_msgs/Header or a builtin_interfaces/Time
    (e.g. Header itself, rosgraph_msgs/Clock): its CDR stamp is then at bytes 4..12."""
    try:
        text = _msg_text(normalize_type(type_name))
    except DefinitionNotFoundError:
        return False
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            return line.split()[0] in ('std_msgs/Header', 'std_msgs/msg/Header', 'Header',
                                       'builtin_interfaces/Time', 'builtin_interfaces/msg/Time')
    return False
