"""Offered QoS profiles in rosbag2's version-9 form: built, converted from rclpy, dumped for a channel."""

from __future__ import annotations

from typing import Dict, List

import yaml

# RMW_DURATION_INFINITE as rmw reports it in Jazzy
INFINITE = {"sec": 9223372036, "nsec": 854775807}


def qos_profile(reliability: str = "reliable", durability: str = "volatile", history: str = "keep_last",
                depth: int = 10, liveliness: str = "automatic") -> Dict:
    """One offered QoS profile in rosbag2's version-9 form (policy names as strings)."""
    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(INFINITE),
        "lifespan": dict(INFINITE),
        "liveliness": liveliness,
        "liveliness_lease_duration": dict(INFINITE),
        "avoid_ros_namespace_conventions": False,
    }


def default_offered_qos(topic: str) -> List[Dict]:
    """What the package's publishers offer (used for offline bags and when discovery gave nothing)."""
    return [qos_profile()]


def _duration_dict(d) -> Dict:
    if isinstance(d, dict):
        return {"sec": int(d["sec"]), "nsec": int(d["nsec"])}
    ns = int(getattr(d, "nanoseconds", 0))
    if ns >= 9223372036854775807 or ns < 0:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_from_rclpy(profile) -> Dict:
    """An rclpy QoSProfile (from TopicEndpointInfo) as a rosbag2 v9 profile dict."""
    def name(policy) -> str:
        s = getattr(policy, "name", str(policy)).lower()
        return "best_effort" if s == "best_effort" else s

    return {
        "history": name(profile.history),
        "depth": int(profile.depth),
        "reliability": name(profile.reliability),
        "durability": name(profile.durability),
        "deadline": _duration_dict(profile.deadline),
        "lifespan": _duration_dict(profile.lifespan),
        "liveliness": name(profile.liveliness),
        "liveliness_lease_duration": _duration_dict(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def _dump_qos_string(profiles: List[Dict]) -> str:
    """The channel-metadata form: rosbag2's YAML::Dump of the profile sequence."""
    if not profiles:
        return ""
    return yaml.safe_dump(profiles, sort_keys=False, default_flow_style=False).rstrip("\n")
