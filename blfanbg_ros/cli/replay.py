"""``blfanbg replay DIR``: republish a bag with its original timing (see replay_node)."""

from __future__ import annotations

import sys


def add_arguments(p) -> None:
    p.add_argument("bag", help="bag directory (rosbag2 layout, MCAP)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1: as recorded)")
    p.add_argument("--clock", type=float, nargs="?", const=40.0, default=None, metavar="HZ",
                   help="publish /clock from the bag's time at HZ (wall clock, default 40 Hz if given "
                        "without a value); the bag's own /clock is then not republished")
    p.add_argument("--loop", action="store_true", help="start again at the end")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    p.add_argument("--delay", type=float, default=0.0, metavar="SEC",
                   help="wait SEC seconds before playing, so subscribers can match")
    p.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                   help="first wait (up to 60 s) until every replayed topic has N subscriptions")
    p.add_argument("--namespace", metavar="NS", default="",
                   help="publish the run's topics under NS (default: the namespace the bag was recorded in)")
    p.add_argument("--wait-for-all-acked", type=float, default=2.0, metavar="SEC",
                   help="at the end, wait up to SEC seconds until reliable subscribers have acknowledged "
                        "every message (default 2; 0 = exit at once)")


def run(args) -> int:
    from blfanbg_ros import bag as B
    from blfanbg_ros.core.replay_options import CLI_CLOCK_RULE, CLI_NAMES, replay_option_problem
    values = {"rate": args.rate, "delay": args.delay, "wait_subscribers": args.wait_for_subscribers,
              "wait_acked": args.wait_for_all_acked}
    if args.clock is not None:  # given: a rate, never "off"
        values = {"clock": args.clock, **values}
    problem = replay_option_problem(values, CLI_NAMES, {"clock": CLI_CLOCK_RULE})
    if problem is None and args.clock is not None and args.topics and set(args.topics) == {"/clock"}:
        problem = ("--topics: only /clock with --clock leaves nothing to replay, rule: name a recorded topic besides "
                   "/clock (--clock makes /clock from the replayed messages' times)")
    if problem:
        print(f"blfanbg replay: error: {problem}", file=sys.stderr)
        return 2
    try:
        # the whole bag checked (CRCs, counts) and every type to replay allowed, before ROS starts
        B.check_replay_types(B.bag_info(args.bag), args.topics)
    except B.BagError as exc:
        print(f"blfanbg replay: error: {exc}", file=sys.stderr)
        return 2
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from blfanbg_ros.ros.replay_node import ReplayNode
    from blfanbg_ros.ros.runtime import StopSignal
    # Not rclpy's signal handlers: they raise KeyboardInterrupt at whatever line runs while their own thread
    # shuts the context down beside it.  A signal only asks the playback to stop (replay_node's doc, Signals).
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = StopSignal().install()
    node = None
    try:
        node = ReplayNode(bag=args.bag, rate=args.rate, clock=args.clock or 0.0, loop=args.loop, topics=args.topics,
                          delay=args.delay, wait_subscribers=args.wait_for_subscribers,
                          wait_acked=args.wait_for_all_acked, namespace=args.namespace)
        n = node.play(lambda: stop.requested)
        if stop.requested:
            print(f"{node.summary(n)}; interrupted", file=sys.stderr)
            return 130
        print(node.summary(n), file=sys.stderr)
        return 0
    except B.BagError as exc:
        print(f"blfanbg replay: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
