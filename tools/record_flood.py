"""Measure recorder loss under a full-rate flood (issue 12 item 4): not a test, a documented command.

    .venv/bin/python tools/record_flood.py [--count 20000] [--topics 10] [--depth 1000] [--runs 3]

Per run: a recorder (python -m blfanbg_ros.ros.recorder_node) on a private domain (LOCALHOST discovery),
then test/bagtool_pub.py publishing --count messages on each of --topics topics as fast as it can
(publisher keep-last --depth, default the nodes' PUBLISHED profile; the publisher waits for the
recorder's acknowledgements before it exits, as the nodes now do), then SIGINT to the recorder; the bag's
per-topic counts against what was published.  Prints one line per run: published, recorded, lost (%).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from blfanbg_ros import bag as B  # noqa: E402
from blfanbg_ros.core import topics as T  # noqa: E402
from blfanbg_ros.ros.runtime import RECORDED_DEPTH  # noqa: E402

PUB = os.path.join(ROOT, "test", "bagtool_pub.py")
JOINT_STATE_TOPICS = [t for t in T.RECORDED if T.TYPES[t] == "sensor_msgs/msg/JointState"]


def one_run(env, out, topics, count, depth) -> tuple:
    rec = subprocess.Popen([sys.executable, "-m", "blfanbg_ros.ros.recorder_node", "--ros-args", "-p", f"output:={out}",
                            "-p", "topics:=[" + ",".join(f"'{t}'" for t in topics) + "]"],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        pub = subprocess.run([sys.executable, PUB, "--topics", *topics, "--count", str(count), "--rate", "1e9",
                              "--depth", str(depth), "--linger", "2.0"], env=env, capture_output=True, text=True,
                             timeout=600)
        line = next(l for l in pub.stdout.splitlines() if l.startswith("PUBLISHED"))
        published, seconds = int(line.split()[1]), float(line.split()[3])
    finally:
        os.killpg(rec.pid, signal.SIGINT)
        _, err = rec.communicate(timeout=60)
    meta = B.read_metadata_yaml(out)
    per_topic = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    return published, seconds, per_topic, err


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=20000, help="messages per topic (default 20000)")
    ap.add_argument("--topics", type=int, default=len(JOINT_STATE_TOPICS), help="how many JointState topics")
    ap.add_argument("--depth", type=int, default=RECORDED_DEPTH,
                    help=f"publisher keep-last depth (default {RECORDED_DEPTH}, the nodes' runtime.RECORDED)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--domain", type=int, default=150 + os.getpid() % 50)
    ap.add_argument("--keep", metavar="DIR", help="keep the bags in DIR (default: a temporary directory)")
    a = ap.parse_args()
    topics = JOINT_STATE_TOPICS[:a.topics]
    env = dict(os.environ, ROS_DOMAIN_ID=str(a.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RMW_IMPLEMENTATION="rmw_fastrtps_cpp", PYTHONUNBUFFERED="1")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    with tempfile.TemporaryDirectory(prefix="record_flood_") as scratch:
        tmp = a.keep or scratch
        env["ROS_LOG_DIR"] = os.path.join(tmp, "log")
        for run in range(a.runs):
            published, seconds, per_topic, err = one_run(env, os.path.join(tmp, f"bag{run}"), topics, a.count, a.depth)
            recorded = sum(per_topic.values())
            lost = published - recorded
            worst = min(per_topic.items(), key=lambda kv: kv[1])
            lost_line = "\n    " + "\n    ".join(l.strip() for l in err.splitlines() if "received," in l)
            print(f"run {run}: {published} published in {seconds:.2f} s ({published / seconds:,.0f} msg/s), "
                  f"{recorded} recorded, {lost} lost ({100.0 * lost / published:.2f} %); fewest: {worst[0]} "
                  f"{worst[1]}/{a.count}  {lost_line}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
