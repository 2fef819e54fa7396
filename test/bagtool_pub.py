"""Test helper (not a test): publish JointState / Clock / commands at a known rate and count.

    python bagtool_pub.py --topics /a /b --count N --rate HZ [--wait-subs 1]

Waits until every publisher has ``--wait-subs`` matched subscriptions, prints ``MATCHED`` (and, with
``--go-on-stdin``, waits for a line on stdin: a test that stops a reader first says go once it has), then
publishes ``count`` messages per topic, message i stamped i*dt (dt = --dt),
paced at ``rate`` rounds per second, and prints ``PUBLISHED <total>``.
"""

import argparse
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--topics", nargs="+", required=True)
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--wait-subs", type=int, default=1)
    ap.add_argument("--depth", type=int, default=1000)
    ap.add_argument("--linger", type=float, default=1.0)
    ap.add_argument("--go-on-stdin", action="store_true", help="after MATCHED, wait for a line on stdin")
    ap.add_argument("--fake-nodes", metavar="PARAMS.yaml",
                    help="also run stand-ins named blfanbg_sim and blfanbg_controller that declare that "
                         "file's parameters (for the recorder's manifest)")
    a = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("bagtool_pub")
    fakes, ex, spinner = [], None, None
    if a.fake_nodes:
        import threading

        from rclpy.executors import MultiThreadedExecutor

        from blfanbg_ros.core.schema import read_params_file, validate_block
        raw = read_params_file(a.fake_nodes)
        ex = MultiThreadedExecutor()
        for name, key in (("blfanbg_sim", "sim"), ("blfanbg_controller", "controller")):
            n = rclpy.create_node(name)
            scenario, options = validate_block(key, raw[key])
            for k, v in {**scenario, **options}.items():
                n.declare_parameter(k, v)
            ex.add_node(n)
            fakes.append(n)
        # Not a daemon: a thread still inside rcl when the interpreter exits aborts the process
        # ("terminate called without an active exception", exit -6); it is stopped and joined below.
        spinner = threading.Thread(target=ex.spin)
        spinner.start()
    try:
        return publish(a, node)
    finally:
        if ex is not None:
            ex.shutdown()
            spinner.join(timeout=10)
        for n in fakes:
            n.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()


def publish(a, node):
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    pubs = []
    for t in a.topics:
        if t == "/clock":
            typ, qos = Clock, QoSProfile(depth=a.depth, reliability=ReliabilityPolicy.BEST_EFFORT)
        elif t == "/effort_controller/commands":
            typ, qos = Float64MultiArray, QoSProfile(depth=a.depth)
        else:
            typ, qos = JointState, QoSProfile(depth=a.depth)
        pubs.append((t, typ, node.create_publisher(typ, t, qos)))
    deadline = time.monotonic() + 20
    while any(p.get_subscription_count() < a.wait_subs for _, _, p in pubs):
        if time.monotonic() > deadline:
            print("NO SUBSCRIBER", flush=True)
            return 1
        time.sleep(0.05)
    time.sleep(0.2)
    print("MATCHED", flush=True)
    if a.go_on_stdin:
        sys.stdin.readline()
    js = JointState()
    js.name = ["joint1", "joint2"]
    clk = Clock()
    cmd = Float64MultiArray()
    t0 = time.perf_counter()
    total = 0
    for i in range(a.count):
        ns = int(round(i * a.dt * 1e9))
        sec, nsec = divmod(ns, 1_000_000_000)
        js.header.stamp.sec = sec
        js.header.stamp.nanosec = nsec
        js.position = [0.001 * i, -0.001 * i]
        js.effort = [float(i), 2.0 * i]
        clk.clock.sec = sec
        clk.clock.nanosec = nsec
        cmd.data = [float(i), -float(i)]
        for t, typ, p in pubs:
            p.publish(clk if typ is Clock else cmd if typ is Float64MultiArray else js)
            total += 1
        target = t0 + (i + 1) / a.rate
        now = time.perf_counter()
        if target > now:
            time.sleep(target - now)
    elapsed = time.perf_counter() - t0
    print(f"PUBLISHED {total} in {elapsed:.3f} s", flush=True)
    # A sample a reader missed is re-sent only after the next heartbeat (Fast DDS: every 3 s); a process that
    # exits first takes it along, and the reader never sees the run's tail (runtime.wait_for_acks)
    from blfanbg_ros.ros.runtime import wait_for_acks
    wait_for_acks([p for _, _, p in pubs], budget_s=10.0)
    time.sleep(a.linger)
    return 0


if __name__ == "__main__":
    sys.exit(main())
