"""Writing an output file (a run's timeseries, figures, summary): a failure (disk full, ...) is one
WriteError naming the file, and the partial file is removed, never left looking complete."""
from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Iterator

from .errors import AffineNHError


class WriteError(AffineNHError):
    """An output file could not be written ("cannot write PATH: No space left on device"); it was removed."""

    def __init__(self, path, reason: str):
        super().__init__(f"cannot write {path}: {reason}")
        self.path, self.reason = Path(path), reason


@contextlib.contextmanager
def writing(path) -> Iterator[Path]:
    """`with writing(path) as p: <write p>`: an OSError becomes WriteError(path) and the partial file is removed."""
    path = Path(path)
    try:
        yield path
    except OSError as exc:
        with contextlib.suppress(OSError):
            path.unlink()
        raise WriteError(path, exc.strerror or str(exc)) from None


def write_text(path, text: str) -> Path:
    """Path(path).write_text(text) under `writing`."""
    with writing(path) as p:
        p.write_text(text)
    return p
