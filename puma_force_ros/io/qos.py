"""The ``offered_qos_profiles`` text that rosbag2 stores for each recorded topic.

rosbag2 (metadata version 9, Jazzy and Kilted) writes the offered QoS profiles of a topic as
one YAML *string*: a sequence of mappings whose policies are lower-case names (``keep_last``,
``reliable``, ``volatile``, ``automatic``, ...) and whose durations are ``{sec, nsec}``
mappings, in yaml-cpp's block style. The same string is the ``offered_qos_profiles`` entry of
the MCAP channel metadata and of the topic in ``metadata.yaml``; ``ros2 bag play`` uses it to
offer matching QoS when it republishes.

rclpy is imported only inside `qos_yaml` when it is handed a ``QoSProfile``, so importing this
module does not load rclpy.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

#: ``RMW_DURATION_INFINITE`` as rosbag2 writes it.
INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807
_INFINITE_NS = 2**63 - 1

_POLICY_NAMES: dict[str, frozenset[str]] = {
    'history': frozenset({'system_default', 'keep_last', 'keep_all', 'unknown'}),
    'reliability': frozenset(
        {'system_default', 'reliable', 'best_effort', 'unknown', 'best_available'}
    ),
    'durability': frozenset(
        {'system_default', 'transient_local', 'volatile', 'unknown', 'best_available'}
    ),
    'liveliness': frozenset(
        {'system_default', 'automatic', 'manual_by_topic', 'unknown', 'best_available'}
    ),
}

#: What a plain description falls back to for keys it leaves out (rclpy's defaults for a
#: publisher created with depth 10).
DEFAULT_PROFILE: dict[str, Any] = {
    'history': 'keep_last',
    'depth': 10,
    'reliability': 'reliable',
    'durability': 'volatile',
    'deadline': 0,
    'lifespan': 0,
    'liveliness': 'system_default',
    'liveliness_lease_duration': 0,
    'avoid_ros_namespace_conventions': False,
}

_DURATION_KEYS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def _policy_name(key: str, value: Any) -> str:
    name = getattr(value, 'name', value)  # rclpy policy enums carry the name
    if not isinstance(name, str) or name.lower() not in _POLICY_NAMES[key]:
        choices = ', '.join(sorted(_POLICY_NAMES[key]))
        raise ValueError(f'QoS {key} must be one of {choices}; got {value!r}.')
    return name.lower()


def _duration(key: str, value: Any) -> tuple[int, int]:
    """Return (sec, nsec) from nanoseconds, an rclpy Duration or a {sec, nsec} mapping."""
    if isinstance(value, Mapping):
        sec, nsec = int(value['sec']), int(value['nsec'])
    else:
        nanoseconds = getattr(value, 'nanoseconds', value)
        if isinstance(nanoseconds, bool) or not isinstance(nanoseconds, int):
            raise ValueError(
                f'QoS {key} must be nanoseconds, an rclpy Duration or {{sec, nsec}}; '
                f'got {value!r}.'
            )
        if nanoseconds >= _INFINITE_NS:
            return INFINITE_SEC, INFINITE_NSEC
        sec, nsec = divmod(nanoseconds, 1_000_000_000)
    if sec < 0 or not 0 <= nsec < 1_000_000_000:
        raise ValueError(f'QoS {key} must be a non-negative duration; got {value!r}.')
    return sec, nsec


def _as_description(profile: Any) -> dict[str, Any]:
    if isinstance(profile, Mapping):
        unknown = set(profile) - set(DEFAULT_PROFILE)
        if unknown:
            raise ValueError(
                f'Unknown QoS keys {sorted(unknown)}; known keys are {sorted(DEFAULT_PROFILE)}.'
            )
        return {**DEFAULT_PROFILE, **profile}
    from rclpy.qos import QoSProfile  # lazy: keeps rclpy out of import time

    if not isinstance(profile, QoSProfile):
        raise TypeError(
            f'A QoS profile must be an rclpy QoSProfile or a mapping; got {type(profile)}.'
        )
    return {key: getattr(profile, key) for key in DEFAULT_PROFILE}


def _one_profile_lines(profile: Any) -> list[str]:
    description = _as_description(profile)
    depth = description['depth']
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 0:
        raise ValueError(f'QoS depth must be a non-negative integer; got {depth!r}.')
    avoid = description['avoid_ros_namespace_conventions']
    if not isinstance(avoid, bool):
        raise ValueError(f'QoS avoid_ros_namespace_conventions must be a bool; got {avoid!r}.')
    durations = {key: _duration(key, description[key]) for key in _DURATION_KEYS}

    def duration_lines(key: str) -> list[str]:
        sec, nsec = durations[key]
        return [f'  {key}:', f'    sec: {sec}', f'    nsec: {nsec}']

    return [
        f'- history: {_policy_name("history", description["history"])}',
        f'  depth: {depth}',
        f'  reliability: {_policy_name("reliability", description["reliability"])}',
        f'  durability: {_policy_name("durability", description["durability"])}',
        *duration_lines('deadline'),
        *duration_lines('lifespan'),
        f'  liveliness: {_policy_name("liveliness", description["liveliness"])}',
        *duration_lines('liveliness_lease_duration'),
        f'  avoid_ros_namespace_conventions: {"true" if avoid else "false"}',
    ]


def qos_yaml(profile: Any | Iterable[Any] | None = None) -> str:
    """Return the ``offered_qos_profiles`` string rosbag2 writes for these profiles.

    Parameters
    ----------
    profile : rclpy.qos.QoSProfile, mapping, sequence of those, or None
        One profile or a list of them (one per publisher). A mapping may give any of the keys
        of `DEFAULT_PROFILE`: policies by name (``'reliable'``) or rclpy enum, durations in
        nanoseconds [ns], as an rclpy ``Duration`` or as ``{'sec': s, 'nsec': ns}``. None
        means one profile of the defaults.

    Returns
    -------
    str
        YAML text, e.g. ``'- history: keep_last\\n  depth: 10\\n  reliability: reliable ...'``
        (no trailing newline, like yaml-cpp's ``Dump``). An empty sequence gives ``'[]'``.

    Raises
    ------
    ValueError
        If a policy name, depth or duration is invalid.
    TypeError
        If a profile is neither a QoSProfile nor a mapping.
    """
    if profile is None:
        profiles: list[Any] = [{}]
    elif isinstance(profile, Mapping) or not isinstance(profile, Iterable):
        profiles = [profile]
    else:
        profiles = list(profile)
    if not profiles:
        return '[]'
    lines: list[str] = []
    for item in profiles:
        lines.extend(_one_profile_lines(item))
    return '\n'.join(lines)
