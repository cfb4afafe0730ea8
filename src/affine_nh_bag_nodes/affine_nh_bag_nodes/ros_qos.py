"""rclpy QoS profiles <-> the rosbag2 (metadata version 9) QoS dicts stored in our bags."""

from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from affine_nh_bag.bagfile import qos_profile

_INFINITE_NS = 0x7FFFFFFFFFFFFFFF


def _ns(duration) -> int | None:
    ns = duration.nanoseconds
    return None if ns >= _INFINITE_NS else ns


def profile_to_dict(qos: QoSProfile) -> dict:
    """An endpoint's QoSProfile as rosbag2 writes it (history 'unknown', depth 0 for remote ends)."""
    return qos_profile(
        history=HistoryPolicy(qos.history).name.lower(), depth=qos.depth,
        reliability=ReliabilityPolicy(qos.reliability).name.lower(),
        durability=DurabilityPolicy(qos.durability).name.lower(),
        deadline_ns=_ns(qos.deadline), lifespan_ns=_ns(qos.lifespan),
        liveliness=LivelinessPolicy(qos.liveliness).name.lower(),
        liveliness_lease_duration_ns=_ns(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def request_for_offers(offers: list[QoSProfile], depth: int) -> QoSProfile:
    """Subscription QoS that matches every publisher (rosbag2's adapt_request_to_offers), deep history."""
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _policy(enum, text: str, default):
    try:
        value = enum[str(text).upper()]
    except KeyError:
        return default
    return default if value.name in ('UNKNOWN', 'SYSTEM_DEFAULT', 'BEST_AVAILABLE') else value


def _duration(d: dict | None) -> Duration | None:
    if not d:
        return None
    ns = int(d.get('sec', 0)) * 1_000_000_000 + int(d.get('nsec', 0))
    if ns >= _INFINITE_NS or ns <= 0:
        return None
    return Duration(nanoseconds=ns)


def dict_to_profile(profiles: list[dict], default_depth: int = 10) -> QoSProfile:
    """Publisher QoS for replay from the recorded offered profiles (first one; defaults where unknown)."""
    p = profiles[0] if profiles else {}
    history = _policy(HistoryPolicy, p.get('history', 'keep_last'), HistoryPolicy.KEEP_LAST)
    depth = int(p.get('depth') or 0) or default_depth
    qos = QoSProfile(
        history=history, depth=depth,
        reliability=_policy(ReliabilityPolicy, p.get('reliability', 'reliable'), ReliabilityPolicy.RELIABLE),
        durability=_policy(DurabilityPolicy, p.get('durability', 'volatile'), DurabilityPolicy.VOLATILE))
    for name in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        value = _duration(p.get(name))
        if value is not None:
            setattr(qos, name, value)
    liveliness = _policy(LivelinessPolicy, p.get('liveliness', 'automatic'), None)
    if liveliness is not None:
        qos.liveliness = liveliness
    return qos
