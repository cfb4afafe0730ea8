"""Writing an output file (a run's timeseries, figures, summary): a failure (disk full, ...) is one
WriteError naming the file, and the partial file is removed, never left looking complete. One run per
output directory: lock_out_dir, the lock run_sim.sh takes (scripts/run_sim.sh, "--out")."""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import time
from pathlib import Path
from typing import Iterator

from .errors import AffineNHError


#: what a run (simulate.sh's, run_sim.sh's) or a study leaves in its directory: another one there would mix them
RUN_FILES = ("summary.json", "timeseries.npz", "timeseries_partial.npz", "config.yaml", "fig2_e1.png",
             "trajectory.png", "bag", "logs", "robustness.json", "robustness.csv", "robustness.png")


def held_run_files(out_dir) -> list[str]:
    """The RUN_FILES that out_dir holds already (none: a new run may write there)."""
    return [name for name in RUN_FILES if (Path(out_dir) / name).exists()]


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


class OutDirBusy(AffineNHError):
    """Another run (run_sim.sh, simulate.sh, analyze.sh) holds the lock of this output directory."""


def _lock_file(out_dir) -> Path:
    """The lock file run_sim.sh uses for out_dir: DIR/out-<sha1 of `realpath -m DIR` and its newline, 16 hex>.lock."""
    lock_dir = Path(os.environ.get("AFFINE_NH_DOMAIN_DIR") or "/tmp/affine_nh_domains")
    digest = hashlib.sha1((os.path.realpath(out_dir) + "\n").encode()).hexdigest()[:16]
    return lock_dir / f"out-{digest}.lock"


def _holder(path: Path) -> str:
    """The first line of a held lock file ("pid N: CMD --out DIR"); the holder writes it just after locking."""
    for _ in range(10):
        with contextlib.suppress(OSError):
            line = path.read_text(errors="replace").partition("\n")[0].strip()
            if line:
                return line
        time.sleep(0.05)
    return "holder unknown"


def _is_ancestor(pid: int) -> bool:
    """pid is a parent of this process (run_sim.sh analysing its own --out while holding the lock)."""
    current = os.getppid()
    while current > 1:
        if current == pid:
            return True
        try:
            stat = Path(f"/proc/{current}/stat").read_text()
        except OSError:
            return False
        current = int(stat.rpartition(")")[2].split()[1])
    return False


def lock_out_dir(out_dir, what: str):
    """Hold the exclusive lock of out_dir for this process's life (the scheme of run_sim.sh), or raise OutDirBusy.

    Returns the open lock file (keep it referenced), or None when no lock file can be made (then unlocked,
    as run_sim.sh) or when an ancestor process holds the lock for this run."""
    path = _lock_file(out_dir)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(OSError):
            path.parent.chmod(0o1777)
        handle = open(path, "a+")
    except OSError:
        return None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        holder = _holder(path)
        pid = holder.split(":")[0].removeprefix("pid ").strip()
        if pid.isdigit() and _is_ancestor(int(pid)):
            return None
        raise OutDirBusy(f"--out {out_dir} is being written by another run ({holder}); wait for it to end, "
                         f"or choose another --out") from None
    handle.truncate(0)
    handle.write(f"pid {os.getpid()}: {what} --out {os.path.realpath(out_dir)}\n")
    handle.flush()
    return handle
