"""``blfanbg docs [--out FILE]``: the parameter reference generated from the schema."""

from __future__ import annotations

from blfanbg_ros.core.schema import render_docs


def add_arguments(p) -> None:
    p.add_argument("--out", help="write here instead of standard output (e.g. docs/parameters.md)")


def run(args) -> int:
    text = render_docs()
    if args.out:
        with open(args.out, "w", encoding="utf-8") as stream:
            stream.write(text)
    else:
        print(text)
    return 0
