"""``blfanbg bench [--quick] [--json FILE]``: measure the hot paths against their ceilings.

Offline controller, plant and closed-loop times of the compiled kernel (paper
arm, planar chain, UR5, Panda) against the paper's 100 us sampling period and
Pinocchio; the kernel's compile and cache-load time; ROS lockstep against a raw rclpy
ping-pong; realtime mode at 1 kHz over DDS with wall-clock stamps (deadline misses, late commands, loop
latency p50/p99/max); the bag writer against a raw mcap writer; ``blfanbg paper`` against
the time its closed loops alone take.  See blfanbg_ros/bench/bench.py and
docs/performance.md.  ``--quick`` finishes in well under a minute.
"""

from __future__ import annotations

import json
import sys

SECTIONS = ("offline", "ros", "realtime", "recorder", "paper")


def add_arguments(p) -> None:
    p.add_argument("--quick", action="store_true",
                   help="fewer rounds and steps, one executor, 0.3 s paper runs (under a minute)")
    p.add_argument("--json", metavar="FILE", help="also write every figure with its ceiling and ratio as JSON")
    p.add_argument("--only", metavar="SECTION", action="append", choices=SECTIONS,
                   help=f"run only this section (repeatable): {', '.join(SECTIONS)}")
    p.add_argument("--skip", metavar="SECTION", action="append", choices=SECTIONS, default=[],
                   help="skip a section (repeatable)")
    p.add_argument("--executor", action="append", choices=("events", "single_threaded"),
                   help="ROS executor(s) to measure (default: events with --quick, both otherwise)")


def run(args) -> int:
    from blfanbg_ros.bench.bench import Progress, format_table, run_bench
    from blfanbg_ros.core.schema import check_output_file
    check_output_file("--json", args.json)  # before minutes of measuring, not after
    sections = [s for s in (args.only or SECTIONS) if s not in args.skip]
    executors = args.executor or (["events"] if args.quick else ["events", "single_threaded"])
    report = run_bench(args.quick, sections, executors, Progress(sys.stderr.isatty()))
    print(format_table(report))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=1)
            f.write("\n")
    return 0
