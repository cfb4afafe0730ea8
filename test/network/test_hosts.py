"""scripts/hosts.sh: namespaced hosts joined by a bridge, links cut and joined, a tbf rate limit,
bad input (exit 2, nothing half-made), and cleanup (down, and the --owner watcher when the
process that made them is killed)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from netns_hosts import HOSTS_SH, NetHosts, hosts_sh, namespaces, netns_unavailable

pytestmark = pytest.mark.skipif(netns_unavailable() is not None, reason=str(netns_unavailable()))

UDP_ECHO = textwrap.dedent("""
    import socket, sys
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("0.0.0.0", 47000)); s.settimeout(float(sys.argv[1]))
    try:
        data, peer = s.recvfrom(100); print("got", data.decode(), "from", peer[0])
    except socket.timeout:
        print("nothing")
""")
UDP_SEND = "import socket, sys, time\nfor _ in range(20):\n" \
           "    socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b'hello', (sys.argv[1], 47000)); time.sleep(0.05)"


def udp_reaches(hosts: NetHosts, sender: str, receiver: str) -> str:
    listener = subprocess.Popen(["ip", "netns", "exec", hosts.namespace(receiver), sys.executable, "-c", UDP_ECHO,
                                 "1.5"], stdout=subprocess.PIPE, text=True)
    time.sleep(0.3)
    subprocess.run(["ip", "netns", "exec", hosts.namespace(sender), sys.executable, "-c", UDP_SEND,
                    hosts.addresses[receiver]], check=True, timeout=10)
    return listener.communicate(timeout=10)[0].strip()


def test_hosts_up_link_rate_down():
    with NetHosts("alpha", "beta", "gamma") as hosts:
        assert sorted(namespaces(hosts.prefix)) == sorted(
            [hosts.prefix + "_sw"] + [hosts.namespace(h) for h in ("alpha", "beta", "gamma")])
        root_addresses = subprocess.run(["ip", "-o", "addr"], capture_output=True, text=True).stdout
        for address in hosts.addresses.values():   # the addresses exist only inside the namespaces
            assert f" {address}/" not in root_addresses
        assert hosts_sh("--prefix", hosts.prefix, "addr", "beta").stdout.strip() == hosts.addresses["beta"]
        assert udp_reaches(hosts, "alpha", "beta") == f"got hello from {hosts.addresses['alpha']}"
        hosts.link("beta", "down")
        assert udp_reaches(hosts, "alpha", "beta") == "nothing"
        assert udp_reaches(hosts, "alpha", "gamma").startswith("got hello")   # only beta is cut off
        hosts.link("beta", "up")
        assert udp_reaches(hosts, "alpha", "beta").startswith("got hello")
        hosts.rate("beta", "1mbit")
        qdisc = subprocess.run(["ip", "netns", "exec", hosts.namespace("beta"), "tc", "qdisc", "show", "dev", "eth0"],
                               capture_output=True, text=True).stdout
        assert "tbf" in qdisc and "rate 1Mbit" in qdisc, qdisc
        assert udp_reaches(hosts, "alpha", "beta").startswith("got hello")
        hosts.rate("beta", "off")
        # a process left running on a host is stopped by down
        sleeper = subprocess.Popen(["bash", str(HOSTS_SH), "--prefix", hosts.prefix, "exec", "gamma", "sleep", "600"])
        time.sleep(0.3)
    assert sleeper.wait(timeout=10) != 0
    assert namespaces(hosts.prefix) == []
    assert not os.path.exists(f"/run/affine_nh_hosts/{hosts.prefix}")


def test_hosts_bad_input_exit_2_nothing_left():
    prefix = f"t{os.getpid()}bad-"
    subprocess.run(["ip", "netns", "add", f"{prefix}beta"], check=True)   # someone else's namespace
    try:
        result = hosts_sh("--prefix", prefix, "up", "alpha", "beta", check=False)
        assert result.returncode == 2, result
        assert f"'{prefix}beta' exists already" in result.stderr
        assert namespaces(prefix) == [f"{prefix}beta"]                     # untouched, nothing added
    finally:
        subprocess.run(["ip", "netns", "del", f"{prefix}beta"])
    for args, message in ((["up", "Alpha"], "host name 'Alpha'"), (["up", "a", "a"], "named twice"),
                          (["exec", "nohost", "true"], "unknown host 'nohost'"),
                          (["link", "nohost", "down"], "unknown host 'nohost'"), (["frob"], "unknown command"),
                          (["--subnet", "8.8.8", "up", "a"], "private /24"),
                          (["up", "--owner", "4194305", "a"], "--owner 4194305: no such process")):
        result = hosts_sh("--prefix", prefix, *args, check=False)
        assert result.returncode == 2 and message in result.stderr, (args, result)
    # no `ip` on PATH
    result = subprocess.run(["/bin/bash", str(HOSTS_SH), "--prefix", prefix, "up", "alpha"], capture_output=True,
                            text=True, timeout=30, env={"PATH": "/nonexistent", "HOME": "/tmp"})
    assert result.returncode == 2 and "'ip' command" in result.stderr, result
    # no permission: an unprivileged user
    result = subprocess.run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", "bash", str(HOSTS_SH),
                             "--prefix", prefix, "up", "alpha"], capture_output=True, text=True, timeout=30,
                            env={**os.environ, "AFFINE_NH_HOSTS_STATE": "/tmp/affine_nh_hosts_nobody"})
    assert result.returncode == 2 and "permission denied" in result.stderr, result
    assert namespaces(prefix) == []


def test_hosts_removed_when_their_owner_is_killed(tmp_path):
    """A test process killed with SIGKILL (no cleanup code runs) leaves no namespace or process."""
    script = tmp_path / "owner.py"
    script.write_text(textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(HOSTS_SH.parents[1] / 'test')!r}); sys.path.insert(0, {str(HOSTS_SH.parents[1] / 'test' / 'network')!r})
        from netns_hosts import NetHosts
        hosts = NetHosts("alpha", "beta").__enter__()
        hosts.run("beta", ["sleep", "600"], domain_id=None, name="sleeper", log_path={str(tmp_path / 'sleep.log')!r})
        print(hosts.prefix, hosts.processes[0].pid, flush=True)
        time.sleep(600)
    """))
    owner = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    prefix, sleeper_pid = owner.stdout.readline().split()
    assert len(namespaces(prefix)) == 3
    os.kill(owner.pid, signal.SIGKILL)
    owner.wait(timeout=10)
    deadline = time.monotonic() + 20
    while namespaces(prefix) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert namespaces(prefix) == []
    assert not os.path.exists(f"/proc/{sleeper_pid}") or "Z" in open(f"/proc/{sleeper_pid}/stat").read().split()[2]
