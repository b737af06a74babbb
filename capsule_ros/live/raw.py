"""Subscribing to any topic of the graph as raw CDR bytes, cheaply (the recorder's poll design).

Three small pieces a generic subscriber needs:

* :func:`matching_qos`: the subscription QoS that matches every publisher's offer
  (reliable unless a publisher is best effort, transient local when every
  publisher is, keep last ``depth``): what rosbag2 and ``capsule_recorder`` do;
* :func:`message_class`: the Python class of ``pkg/msg/Name`` (the type support
  rclpy needs even for a raw subscription);
* :func:`take_all`: take everything queued on a raw subscription without an
  executor wake-up per message (rclpy's executor costs far more per wake-up
  than per message; see benchmarks/RESULTS-recorder.md).

Candidates to share with ``nodes/recorder.py`` (which has the same three ideas
inline); the policy rule is expressed with :func:`capsule_ros.bag.qos.qos_to_dict`.
"""
from __future__ import annotations

import importlib
from typing import Any, Callable, Iterable

from capsule_ros.bag.qos import qos_to_dict

__all__ = ['matching_policies', 'matching_qos', 'message_class', 'take_all']


def matching_policies(offers: Iterable[Any]) -> tuple[bool, bool]:
    """(reliable, transient_local) a subscriber asks for to match every offered profile.

    ``offers``: rclpy ``QoSProfile`` objects (``TopicEndpointInfo.qos_profile``)
    or rosbag2's profile dicts.  Reliable only when every publisher offers
    reliable (a reliable reader does not match a best-effort writer); transient
    local only when every publisher offers it (else volatile).  No offers: reliable,
    volatile.
    """
    items = [qos_to_dict(o) for o in offers]
    reliable = all(p['reliability'] == 'reliable' for p in items)
    latched = bool(items) and all(p['durability'] == 'transient_local' for p in items)
    return reliable, latched


def matching_qos(offers: Iterable[Any], depth: int) -> Any:
    """rclpy ``QoSProfile`` (keep last ``depth``) with :func:`matching_policies`."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable, latched = matching_policies(offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def message_class(type_name: str) -> Any:
    """``'geometry_msgs/msg/PoseStamped'`` -> the generated message class (ImportError/ValueError)."""
    parts = type_name.split('/')
    if len(parts) != 3:
        raise ValueError(f'message type name {type_name!r} is not pkg/msg/Name')
    package, namespace, name = parts
    try:
        return getattr(importlib.import_module(f'{package}.{namespace}'), name)
    except AttributeError:
        raise ImportError(f'{package}.{namespace} has no {name}') from None


def take_all(subscription: Any, msg_type: Any, limit: int,
             deliver: Callable[[bytes, dict], None]) -> int:
    """Take up to ``limit`` queued messages of a raw subscription, ``deliver(data, info)`` each.

    ``info`` is rmw's message info dict (``received_timestamp``,
    ``source_timestamp`` in ns, ``publication_sequence_number`` ...).  Returns the
    number taken (0 when the queue was empty).  The subscription must have been
    created with ``raw=True`` on a node that no executor spins.
    """
    count = 0
    handle = subscription.handle
    with handle:
        take = handle.take_message
        while count < limit:
            got = take(msg_type, True)
            if got is None:
                break
            deliver(got[0], got[1])
            count += 1
    return count
