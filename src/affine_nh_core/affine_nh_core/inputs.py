"""Files a user names (--config, --vessel, a system file, a bag) and the one YAML loader: a FIFO, a
directory or an oversized file is refused at once (never read blocking), a key given twice is an
error, and a value quoted in a message is abbreviated."""
from __future__ import annotations

import os
import re
import stat
from pathlib import Path

import yaml

from .errors import ConfigError

#: a configuration, vessel or system file is a few kB; a larger one is a mistake (and slow to parse)
MAX_TEXT_BYTES = 1 << 20


def check_input_file(path, what: str, max_bytes: int | None = MAX_TEXT_BYTES) -> Path:
    """Path of a readable regular file of at most max_bytes, else ConfigError(what, ...) saying why."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise ConfigError(what, f"cannot read {p}: no such file") from None
    except OSError as exc:
        raise ConfigError(what, f"cannot read {p}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(what, f"is a directory: {p} (give a file)")
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(what, f"is not a regular file: {p} (a FIFO, socket or device is never read)")
    if not os.access(p, os.R_OK):
        raise ConfigError(what, f"is not readable (permission denied): {p}")
    if max_bytes is not None and st.st_size > max_bytes:
        raise ConfigError(what, f"is {st.st_size} bytes, more than the {max_bytes} bytes such a file may have: {p}")
    return p


def reason(exc: ConfigError) -> str:
    """The message of a ConfigError without its leading key, to put under another one."""
    return str(exc)[len(exc.key) + 2:]


def read_input_bytes(path, what: str, max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of check_input_file(path); opened non-blocking, so a file swapped for a FIFO cannot hang."""
    p = check_input_file(path, what, max_bytes)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
        with os.fdopen(fd, "rb") as handle:
            if not stat.S_ISREG(os.fstat(handle.fileno()).st_mode):
                raise ConfigError(what, f"is not a regular file: {p}")
            data = handle.read(max_bytes + 1)
    except OSError as exc:
        raise ConfigError(what, f"cannot read {p}: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise ConfigError(what, f"is more than the {max_bytes} bytes such a file may have: {p}")
    return data


def read_input_text(path, what: str, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """read_input_bytes decoded as UTF-8 (ConfigError when it is not text)."""
    try:
        return read_input_bytes(path, what, max_bytes).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(what, f"is not UTF-8 text (byte {exc.start}): {path}") from None


def abbreviate(value, limit: int = 120) -> str:
    """repr-like text of value for a message, at most ~limit characters ("[0.0, 0.0, ... (1000000 values)]")."""
    text = repr(value)
    if len(text) <= limit:
        return text
    count = f" ({len(value)} values)" if isinstance(value, (list, tuple, dict, str)) else ""
    return f"{text[:limit]}...{count}"


# ---- the YAML loader of every configuration, vessel and system file --------------------------
class DuplicateKeyError(yaml.YAMLError):
    """A mapping gives a key twice (PyYAML would keep the last one silently)."""


class _YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 floats: `1e-4` is a number (YAML 1.1 wants `1.0e-4`
    and PyYAML reads `1e-4` as a string)."""


_YamlLoader.yaml_implicit_resolvers = {
    first: [r for r in resolvers if r[0] != "tag:yaml.org,2002:float"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_YamlLoader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(r"""^(?:
     [-+]?[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
    |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X), list("-+0123456789."))


def _check_duplicates(node, path: tuple, seen: set) -> None:
    """DuplicateKeyError naming the dotted key and both lines for a key given twice in one mapping."""
    if id(node) in seen:
        return
    seen.add(id(node))
    if isinstance(node, yaml.MappingNode):
        first_line: dict = {}
        for key_node, value_node in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else None
            if key is not None and key_node.tag != "tag:yaml.org,2002:merge":
                if key in first_line:
                    dotted = ".".join(path + (key,))
                    raise DuplicateKeyError(f"{dotted} is given twice (lines {first_line[key]} and "
                                            f"{key_node.start_mark.line + 1}); keep one")
                first_line[key] = key_node.start_mark.line + 1
            _check_duplicates(value_node, path + ((key,) if key is not None else ()), seen)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _check_duplicates(item, path[:-1] + (f"{path[-1]}[{i}]",) if path else (f"[{i}]",), seen)


def yaml_load(text: str):
    """Parse YAML text as the configuration reads it (safe loader, YAML 1.2 floats such as 1e-4);
    DuplicateKeyError when a mapping gives a key twice."""
    loader = _YamlLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_duplicates(node, (), set())
        return loader.construct_document(node)
    finally:
        loader.dispose()
