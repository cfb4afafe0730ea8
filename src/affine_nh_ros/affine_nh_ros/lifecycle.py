"""Driving managed nodes over their lifecycle services: what `ros2 lifecycle get|set` does, without ros2cli.

`python -m affine_nh_ros.lifecycle [--namespace NS] [--timeout S] NODE[,NODE...] COMMAND [COMMAND ...]`
runs the COMMANDs (get, configure, activate, deactivate, cleanup, shutdown) on each NODE in turn, in
one process, and prints one line per node: `NODE: configure -> inactive, activate -> active`.
Exit 0 all done; 1 a node was not found on the graph within the timeout, or a transition was refused
or failed (the message names the node, its current state and the transitions it allows); 2 bad usage.
scripts/lifecycle.sh and scripts/run_sim.sh call it (docs/interfaces.md, "Lifecycle").
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .signals import ignore_from_now
from .topics import DEFAULT_NAMESPACE

#: the commands, as `ros2 lifecycle set` labels them (shutdown: the label the current state offers)
TRANSITIONS = ("configure", "activate", "deactivate", "cleanup", "shutdown")
COMMANDS = ("get",) + TRANSITIONS
#: the managed nodes of the suite (node names in DEFAULT_NAMESPACE)
MANAGED_NODES = ("controller_node", "vehicle_bridge")


class LifecycleError(Exception):
    """A node not found, or a transition refused or failed; the message says which and why."""


class LifecycleClient:
    """The lifecycle services (get_state, get_available_transitions, change_state) of one managed node."""

    def __init__(self, node: Node, target: str):
        self.node = node
        self.target = target
        self.get_state_client = node.create_client(GetState, f"{target}/get_state")
        self.transitions_client = node.create_client(GetAvailableTransitions, f"{target}/get_available_transitions")
        self.change_client = node.create_client(ChangeState, f"{target}/change_state")

    def wait(self, timeout: float) -> None:
        """Until the node's services are on the graph; LifecycleError after `timeout` s."""
        deadline = time.monotonic() + timeout
        for client in (self.get_state_client, self.transitions_client, self.change_client):
            if not client.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                namespace = self.target.rsplit("/", 1)[0] or "/"
                raise LifecycleError(
                    f"node {self.target} not found on the graph within {timeout:g} s (namespace {namespace}, "
                    f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0 (unset)')}): is it running, in this "
                    "namespace and on this domain? (scripts/run_sim.sh prints its ROS_DOMAIN_ID)")

    def _call(self, client, request, timeout: float, attempt: float | None = None):
        """The response; a query (`attempt` s each) is sent again until `timeout`: a node restarted under
        the same name leaves its dead predecessor's services on the graph for a while, so a service
        can be 'available' before the new node's has matched this client, and the first request is lost."""
        deadline = time.monotonic() + timeout
        while True:
            future = client.call_async(request)
            wait = timeout if attempt is None else min(attempt, max(0.0, deadline - time.monotonic()))
            rclpy.spin_until_future_complete(self.node, future, timeout_sec=wait)
            if future.done():
                return future.result()
            client.remove_pending_request(future)
            if attempt is None or time.monotonic() >= deadline:
                raise LifecycleError(f"node {self.target}: no answer from {client.srv_name} within {timeout:g} s")

    def state(self, timeout: float = 10.0) -> str:
        return self._call(self.get_state_client, GetState.Request(), timeout, attempt=1.0).current_state.label

    def allowed(self, timeout: float = 10.0) -> list[str]:
        """Labels of the transitions the current state allows (without the error-processing ones)."""
        response = self._call(self.transitions_client, GetAvailableTransitions.Request(), timeout, attempt=1.0)
        labels = [t.transition.label for t in response.available_transitions]
        return [label for label in labels if label in TRANSITIONS]

    def change(self, label: str, timeout: float = 30.0) -> str:
        """Trigger the transition `label`; the new state, or LifecycleError when refused or failed."""
        before, allowed = self.state(), self.allowed()
        if label not in allowed:
            raise LifecycleError(f"node {self.target}: transition '{label}' refused in state '{before}' "
                                 f"(allowed: {', '.join(allowed) or 'none'})")
        request = ChangeState.Request(transition=Transition(label=label))
        deadline = time.monotonic() + timeout
        while True:     # a lost request (see _call) is sent again only while the state has not moved
            try:
                success = self._call(self.change_client, request, 2.0).success
                break
            except LifecycleError:
                if self.state() != before:
                    success = True
                    break
                if time.monotonic() >= deadline:
                    raise
        # a node of ours ends its process once finalized: a successful shutdown is not asked about again
        after = "finalized" if success and label == "shutdown" else self.state()
        if not success:
            raise LifecycleError(f"node {self.target}: transition '{label}' from '{before}' failed, now in state "
                                 f"'{after}' (see the node's log; allowed now: {', '.join(self.allowed()) or 'none'})")
        return after


def full_name(name: str, namespace: str) -> str:
    """/NS/NAME for a bare node name; an absolute name stays as it is."""
    return name if name.startswith("/") else f"{namespace.rstrip('/')}/{name}"


def drive(node: Node, targets: list[str], commands: list[str], timeout: float, out=print) -> None:
    """Run `commands` on each of `targets` in turn, one line of output per target."""
    for target in targets:
        client = LifecycleClient(node, target)
        client.wait(timeout)
        steps = []
        for command in commands:
            if command == "get":
                steps.append(f"state {client.state()} (allowed: {', '.join(client.allowed()) or 'none'})")
            else:
                steps.append(f"{command} -> {client.change(command)}")
        out(f"{target.rsplit('/', 1)[-1]}: {', '.join(steps)}")


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=os.environ.get("AFFINE_NH_PROG", "python -m affine_nh_ros.lifecycle"),
                                     description="drive managed nodes through their lifecycle services")
    parser.add_argument("--namespace", default=DEFAULT_NAMESPACE, help=f"default {DEFAULT_NAMESPACE}")
    parser.add_argument("--timeout", type=float, default=10.0, help="s to wait for each node (default 10)")
    parser.add_argument("--prefix", default="", help="prefix of each output line")
    parser.add_argument("nodes", help=f"NODE[,NODE...]: {', '.join(MANAGED_NODES)} (or a full /NS/NAME)")
    parser.add_argument("commands", nargs="+", metavar="COMMAND", help=" | ".join(COMMANDS))
    args = parser.parse_args(argv)
    for command in args.commands:
        if command not in COMMANDS:
            parser.error(f"unknown command '{command}' (one of: {', '.join(COMMANDS)})")
    for name in args.nodes.split(","):
        if not name.startswith("/") and name not in MANAGED_NODES:
            parser.error(f"unknown node '{name}' (managed nodes: {', '.join(MANAGED_NODES)})")
    if args.timeout <= 0:
        parser.error(f"--timeout must be > 0, got {args.timeout:g}")
    return args


_ENDING = []     # non-empty once the process is ending: a later SIGINT/SIGTERM is ignored


def _interrupt(signum, frame) -> None:
    """The first SIGINT/SIGTERM ends the process (exit 130); later ones do nothing, so that a second signal
    (Ctrl-C to run_sim.sh's group, then run_sim.sh's own SIGTERM) cannot interrupt the teardown, which
    ignores them from its start (signals.ignore_from_now)."""
    if _ENDING:
        return
    _ENDING.append(signum)
    raise KeyboardInterrupt


def _quiet_fastdds() -> None:
    """Fast DDS's own log off for this client (config/fastdds_lifecycle_client.xml says why), unless the user
    chose a profiles file of their own (scripts/env.sh's default, fastdds_profiles.xml, is replaced)."""
    root = Path(os.environ.get("AFFINE_NH_ROOT") or Path(__file__).resolve().parents[3])
    quiet = root / "config" / "fastdds_lifecycle_client.xml"
    chosen = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")
    if quiet.is_file() and (not chosen or Path(chosen).resolve() == (root / "config" / "fastdds_profiles.xml").resolve()):
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(quiet)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    _quiet_fastdds()
    # SIGINT and SIGTERM end the process at once (rclpy's own handlers would only shut the context down,
    # and a background job of a script starts with SIGINT ignored)
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    prog = os.environ.get("AFFINE_NH_PROG", "lifecycle")
    node = None
    try:
        rclpy.init(args=["--ros-args", "--disable-rosout-logs"], signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(f"lifecycle_client_{os.getpid()}", start_parameter_services=False)
        drive(node, [full_name(n, args.namespace) for n in args.nodes.split(",")], args.commands, args.timeout,
              out=lambda line: print(args.prefix + line, flush=True))
        return 0
    except LifecycleError as exc:
        print(f"{prog}: {exc}", file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:   # (said: a Ctrl-C of lifecycle.sh ended it without a word)
        name = signal.Signals(_ENDING[0]).name if _ENDING and _ENDING[0] else "SIGINT"
        print(f"{prog}: interrupted ({name}); the transitions printed above were made, no other", file=sys.stderr,
              flush=True)
        return 130
    finally:
        _teardown(node)


def _teardown(node: Node | None) -> None:
    """Destroy the node and shut rclpy down; a signal from now on is ignored (the work is done or given up),
    up to the process's end: a SIGTERM right after a Ctrl-C ended the client with -15, not 130."""
    _ENDING.append(0)
    ignore_from_now()
    if node is not None:
        node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown(uninstall_handlers=False)   # (uninstalling would put SIG_DFL back for a moment)


if __name__ == "__main__":
    raise SystemExit(main())
