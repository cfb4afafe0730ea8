"""Separate network hosts for tests: scripts/hosts.sh from Python, plus ROS processes placed on them.

    with NetHosts("plant", "ctrl") as hosts:          # namespaces t<pid>x-plant, t<pid>x-ctrl
        proc = hosts.ros_run("plant", "affine_nh_sim", "plant_node", "--ros-args", ..., domain_id=d)
        hosts.link("plant", "down")                   # partition; "up" joins it again
        hosts.rate("plant", "1mbit")                  # tc tbf both ways on plant's link
    # on exit (and when this process dies, via hosts.sh's --owner watcher): processes stopped,
    # namespaces removed

Processes on a host get ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET and the UDP-only Fast DDS profile
config/fastdds_multihost.xml (shared memory would cross the namespaces through /dev/shm).
"""
from __future__ import annotations

import itertools
import os
import subprocess
from pathlib import Path

from helpers import RosProcess, executable_path

REPO = Path(__file__).resolve().parents[2]
HOSTS_SH = REPO / "scripts" / "hosts.sh"
MULTIHOST_PROFILE = REPO / "config" / "fastdds_multihost.xml"
_sets = itertools.count()


def netns_unavailable() -> str | None:
    """Why network namespaces cannot be made here (None when they can): the reason for a skip."""
    if os.geteuid() != 0:
        return "network namespaces need root (these tests run as root in CI)"
    if subprocess.run(["sh", "-c", "command -v ip && command -v tc"], capture_output=True).returncode != 0:
        return "iproute2 (ip, tc) is not installed"
    return None


def multihost_env() -> dict[str, str]:
    return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
            "FASTRTPS_DEFAULT_PROFILES_FILE": str(MULTIHOST_PROFILE)}


def hosts_sh(*args: str, check: bool = True, env: dict | None = None) -> subprocess.CompletedProcess:
    result = subprocess.run(["bash", str(HOSTS_SH), *args], capture_output=True, text=True, timeout=60,
                            env=env)
    if check and result.returncode != 0:
        raise RuntimeError(f"hosts.sh {' '.join(args)} exited {result.returncode}: {result.stderr.strip()}")
    return result


def namespaces(prefix: str) -> list[str]:
    """Network namespaces whose name starts with prefix."""
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in out.splitlines() if line.startswith(prefix)]


class NetHosts:
    """A set of namespaced hosts joined by a bridge; removed on exit, or when this process ends."""

    def __init__(self, *names: str) -> None:
        self.names = names
        self.prefix = f"t{os.getpid()}{next(_sets)}-"
        self.processes: list[RosProcess] = []
        self.addresses: dict[str, str] = {}

    def __enter__(self) -> "NetHosts":
        out = hosts_sh("--prefix", self.prefix, "up", "--owner", str(os.getpid()), *self.names).stdout
        for line in out.splitlines():
            host, _, address = line.split()
            self.addresses[host] = address
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        errors = []
        for proc in reversed(self.processes):
            try:
                proc.stop()
            except Exception as exc:  # keep stopping the others
                errors.append(f"{proc.name}: {exc}")
        hosts_sh("--prefix", self.prefix, "down", check=False)
        if errors:
            raise RuntimeError("could not stop: " + "; ".join(errors))

    # ---- the links ---------------------------------------------------------------------------
    def link(self, host: str, state: str) -> None:
        hosts_sh("--prefix", self.prefix, "link", host, state)

    def rate(self, host: str, rate: str) -> None:
        hosts_sh("--prefix", self.prefix, "rate", host, rate)

    def namespace(self, host: str) -> str:
        return f"{self.prefix}{host}"

    # ---- processes on a host -----------------------------------------------------------------
    def run(self, host: str, argv, *, domain_id: int, name: str, log_path, env=None) -> RosProcess:
        """argv on `host` (ip netns exec keeps the pid: signals reach the process itself)."""
        full_env = multihost_env()
        full_env.update(env or {})
        proc = RosProcess(["ip", "netns", "exec", self.namespace(host), *map(str, argv)], domain_id=domain_id,
                          env=full_env, log_path=log_path, name=name)
        self.processes.append(proc)
        return proc

    def ros_run(self, host: str, package: str, executable: str, *args: str, domain_id: int, log_path,
                name: str | None = None, env=None) -> RosProcess:
        return self.run(host, [executable_path(package, executable), *args], domain_id=domain_id,
                        name=name or executable, log_path=log_path, env=env)
