"""GraphGuard: one run per ROS graph (docs/interfaces.md, "One run per domain")."""
from __future__ import annotations

import os
from collections import Counter
from typing import Callable

from rclpy.node import Node

from .topics import SUITE_TOPICS


class GraphGuard:
    """One run per ROS graph: stop the run when a suite topic has an endpoint that is not the run's own.

    The rule (docs/interfaces.md, "One run per domain"): each node of the run (`run_nodes`, by node
    name) has at most one publisher and one subscription on each of SUITE_TOPICS. An endpoint of any
    other node (a stray node, `ros2 topic pub`/`echo`) or a second one under a run node's name (a second
    run's node) is foreign: the data would mix, so `on_foreign(message)` is called once. Checked every
    PERIOD s of wall time; the endpoint lists are read only when a count changed (at start-up).

    An endpoint listed without a node name counts as the node it was seen under before (by its GID): a
    participant dropped for a missed lease (a process stopped past it: SIGSTOP, a starved recorder) is
    re-discovered with its endpoints but, in the graph cache, without its node names (which may never come
    again). An unnamed endpoint never seen named counts as foreign after UNNAMED_CHECKS checks.
    """
    PERIOD = 0.5
    #: checks an endpoint may stay without a node name (discovery in progress) before it counts as foreign
    UNNAMED_CHECKS = 10
    _UNKNOWN = "_NODE_NAME_UNKNOWN_"

    def __init__(self, node: Node, run_nodes: list[str], on_foreign: Callable[[str], None]):
        self.node = node
        self.run_nodes = list(run_nodes)
        self.on_foreign = on_foreign
        self.topics = [node.resolve_topic_name(t) for t in SUITE_TOPICS]
        self.counts: dict[tuple[str, str], int] = {}
        self.unnamed_checks = 0
        self.names_by_gid: dict[bytes, tuple[str, str]] = {}   # endpoint GID -> (namespace, node name) once seen
        self.tripped = False
        self.timer = node.create_timer(self.PERIOD, self.check)

    def check(self) -> None:
        if self.tripped:
            return
        node = self.node
        unnamed = False
        for topic in self.topics:
            for kind, count, infos in (("publisher", node.count_publishers, node.get_publishers_info_by_topic),
                                       ("subscription", node.count_subscribers,
                                        node.get_subscriptions_info_by_topic)):
                n = count(topic)
                if self.counts.get((topic, kind)) == n:
                    continue
                foreign, waiting = self.foreign(infos(topic))
                if not waiting:
                    self.counts[(topic, kind)] = n      # read again next time while a name is unknown
                unnamed = unnamed or waiting
                if foreign:
                    self.trip(kind, topic, foreign)
                    return
        self.unnamed_checks = self.unnamed_checks + 1 if unnamed else 0
        self.check_names()

    def check_names(self) -> None:
        """A second node under a run node's name, with or without endpoints on the suite's topics (a
        managed node left unconfigured has none, and would answer the run's lifecycle requests)."""
        namespace = self.node.get_namespace().rstrip("/")
        # with_enclaves: get_node_names_and_namespaces() lists a name once however many nodes carry it
        names = Counter(name for name, ns, _enclave in self.node.get_node_names_and_namespaces_with_enclaves()
                        if ns.rstrip("/") == namespace and name in self.run_nodes)
        twice = sorted(name for name, n in names.items() if n > 1)
        if twice:
            self.trip("node", "the graph", [
                f"a second node named {namespace}/{twice[0]} (another run's, one started by hand, or one killed less "
                "than about 20 s ago: DDS keeps a dead process's endpoints until its lease ends; "
                f"find a live one with: pgrep -af {twice[0]})"])

    def trip(self, kind: str, topic: str, foreign: list[str]) -> None:
        self.tripped = True
        self.on_foreign(
            f"foreign {kind} on {topic}: {'; '.join(foreign)} (this run's nodes: {', '.join(self.run_nodes)}; "
            f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}). Another run or a stray node on this domain "
            "would mix its messages into the run's: stop it, or run on a free domain (unset ROS_DOMAIN_ID)")

    def foreign(self, endpoints) -> tuple[list[str], bool]:
        """(the endpoints beyond one per run node, described by node; whether a node name is not known yet)."""
        seen = Counter()
        found = []
        waiting = False
        for info in endpoints:
            name, namespace = self.named(info)
            if not name:   # discovered before its participant's node list
                waiting = True
                if self.unnamed_checks >= self.UNNAMED_CHECKS:
                    found.append(f"an endpoint without a ROS node name (still unnamed after "
                                 f"{self.UNNAMED_CHECKS * self.PERIOD:g} s)")
                continue
            fqn = namespace.rstrip("/") + "/" + name
            seen[name] += 1
            if name not in self.run_nodes:
                found.append(f"node {fqn} is not part of this run")
            elif seen[name] == 2:
                found.append(f"a second node named {fqn} (another run's, one started by hand, or one killed less "
                             "than about 20 s ago: DDS keeps a dead process's endpoints until its lease ends; "
                             f"find a live one with: pgrep -af {name})")
        return found, waiting

    def named(self, info) -> tuple[str, str]:
        """(node name, namespace) of an endpoint: as listed, else as its GID was listed before ("" if never)."""
        gid = bytes(info.endpoint_gid)
        if info.node_name and info.node_name != self._UNKNOWN:
            self.names_by_gid[gid] = (info.node_name, info.node_namespace)
            return info.node_name, info.node_namespace
        return self.names_by_gid.get(gid, ("", ""))
