"""``blfanbg docs [--out FILE]``: the parameter reference generated from the schema, on standard output or
into FILE (``make docs`` writes docs/parameters.md)."""

from __future__ import annotations

import sys

from blfanbg_ros.core.schema import check_output_file, render_docs


def add_arguments(p) -> None:
    p.add_argument("--out", metavar="FILE", help="write it into FILE instead of printing it "
                                                 "(make docs: --out docs/parameters.md)")


def run(args) -> int:
    check_output_file("--out", args.out)
    text = render_docs()
    if args.out:
        with open(args.out, "w", encoding="utf-8") as stream:
            stream.write(text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)  # the same bytes as --out writes
    return 0
