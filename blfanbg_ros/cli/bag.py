"""``blfanbg bag info DIR`` and ``blfanbg bag recover DIR``."""

from __future__ import annotations

import sys


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="bag_command", metavar="ACTION")
    sub.required = True
    info = sub.add_parser("info", help="duration, start/end, messages per topic (like ros2 bag info)")
    info.add_argument("bag", help="bag directory or .mcap file")
    info.add_argument("--manifest", action="store_true", help="also print the run manifest (values over 200 "
                      "characters, the parameter JSON, cut short; --full prints them whole)")
    info.add_argument("--full", action="store_true", help="with --manifest: every value whole")
    rec = sub.add_parser("recover", help="rebuild the index, summary and metadata.yaml of a bag whose "
                                         "recorder died (SIGKILL, power loss)")
    rec.add_argument("bag", help="bag directory or .mcap file")
    rec.add_argument("--no-backup", action="store_true", help="do not keep the damaged file as <file>.orig")


def run(args) -> int:
    from blfanbg_ros import bag as B
    try:
        if args.bag_command == "info":
            if args.full and not args.manifest:
                print("blfanbg bag info: error: --full without --manifest, rule: goes with --manifest", file=sys.stderr)
                return 2
            meta = B.bag_info(args.bag)
            print(B.format_info(meta, args.bag))
            if args.manifest:
                man = B.read_manifest(args.bag)
                for k in sorted(man):
                    v = man[k]
                    print(f"manifest {k}: {v if args.full or len(v) <= 200 else v[:200] + '...'}")
            return 0
        report = B.recover(args.bag, keep_backup=not args.no_backup)
        state = "had an intact summary (rewritten)" if report.had_summary else \
            f"was unfinished; {report.lost_bytes} bytes at the end could not be used"
        print(f"recovered {report.file}: {report.messages} messages in {report.chunks} chunks; the file {state}"
              + (f"; {report.note}" if report.note else "")
              + (f"; original kept as {report.backup}" if report.backup else ""))
        return 0
    except B.BagError as exc:
        print(f"blfanbg bag {args.bag_command}: error: {exc}", file=sys.stderr)
        return 2
