"""QoS profiles as rosbag2 (metadata version 9, Jazzy) serializes them.

rosbag2 writes the publishers' offered profiles into the MCAP channel metadata
key ``offered_qos_profiles`` as a YAML sequence of maps, policies as the rmw
short strings (``keep_last``, ``reliable``, ``volatile``, ``automatic``,
``unknown`` ...), durations as ``{sec, nsec}`` with infinity as
``{sec: 9223372036, nsec: 854775807}``.  Works on rclpy ``QoSProfile`` objects
(duck typed, no rclpy import) or on plain dicts already in that form.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping

import yaml

__all__ = ['qos_to_dict', 'qos_profiles_yaml', 'parse_qos_profiles_yaml']

_INFINITE_NS = 2**63 - 1
_POLICIES = ('history', 'reliability', 'durability', 'liveliness')


def _policy(value: Any) -> str:
    """rmw short string of an rclpy policy enum (or a string/int already)."""
    if isinstance(value, str):
        return value
    name = getattr(value, 'name', None)
    if name is None:
        return str(value)
    name = name.lower()
    return 'unknown' if name.endswith('unknown') else name


def _duration(value: Any) -> dict[str, int]:
    """``{sec, nsec}`` of an rclpy Duration, integer nanoseconds, or such a dict."""
    if isinstance(value, Mapping):
        return {'sec': int(value['sec']), 'nsec': int(value['nsec'])}
    ns = int(getattr(value, 'nanoseconds', value))
    if ns >= _INFINITE_NS:
        ns = _INFINITE_NS
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_to_dict(qos: Any) -> dict[str, Any]:
    """One profile as rosbag2's YAML map (key order as rosbag2 writes it)."""
    get = qos.get if isinstance(qos, Mapping) else lambda key: getattr(qos, key)
    return {
        'history': _policy(get('history')),
        'depth': int(get('depth')),
        'reliability': _policy(get('reliability')),
        'durability': _policy(get('durability')),
        'deadline': _duration(get('deadline')),
        'lifespan': _duration(get('lifespan')),
        'liveliness': _policy(get('liveliness')),
        'liveliness_lease_duration': _duration(get('liveliness_lease_duration')),
        'avoid_ros_namespace_conventions': bool(get('avoid_ros_namespace_conventions')),
    }


def qos_profiles_yaml(profiles: Iterable[Any]) -> str:
    """The ``offered_qos_profiles`` string: a YAML sequence (``''`` when there are none)."""
    items = [qos_to_dict(p) for p in profiles]
    if not items:
        return ''
    return yaml.safe_dump(items, sort_keys=False, default_flow_style=False)


def parse_qos_profiles_yaml(text: str) -> list[dict[str, Any]]:
    """Inverse of :func:`qos_profiles_yaml` (accepts rosbag2's older integer policies too)."""
    if not text:
        return []
    items = yaml.safe_load(text)
    if not isinstance(items, list):
        raise ValueError(f'offered_qos_profiles is not a YAML sequence: {text[:80]!r}')
    return items
