"""Test helper (not a test): subscribe, note each message's arrival time and stamp, print JSON.

    python bagtool_listen.py --topics /joint_states /clock --count 40 --timeout 20

Stops once the first topic has ``count`` messages (or at the timeout) and
prints ``{"topic": [[arrival_monotonic_s, stamp_ns], ...], ...}``; prints
``READY`` once its subscriptions exist.
"""

import argparse
import json
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

from blfanbg_ros.core import topics as T
from blfanbg_ros.ros.recorder_node import message_class


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--topics", nargs="+", required=True)
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--timeout", type=float, default=20.0)
    a = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("bagtool_listen")
    got = {t: [] for t in a.topics}

    def make_cb(topic):
        def cb(msg):
            stamp = msg.clock if topic == T.CLOCK else msg.header.stamp
            got[topic].append([time.monotonic(), stamp.sec * 1_000_000_000 + stamp.nanosec])
        return cb

    for t in a.topics:
        # Reliable on every topic, /clock too: the tests count exact messages, and best effort may drop.
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(message_class(T.TYPES[t]), t, make_cb(t), qos)
    print("READY", flush=True)
    end = time.monotonic() + a.timeout
    while time.monotonic() < end and len(got[a.topics[0]]) < a.count:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps(got), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
