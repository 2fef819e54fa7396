"""Output paths of commands that read bags: checked before the work, and names from bag content made safe.

A bag is input from anywhere, so a name taken from it (the manifest's
``scenario`` or ``controller``) is reduced by :func:`safe_name` to one file
name of letters, digits, ``.``, ``_`` and ``-``, and every output file is
placed by :func:`confined_path`, which refuses a path that resolves (through
a link) outside the output directory.  The directory itself is checked before
any work by ``core.schema.check_output_dir``, as every command's output is.
"""

from __future__ import annotations

import os
import re

from blfanbg_ros.bag.errors import OutputPathError

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")
MAX_NAME_LENGTH = 100  # characters of a name taken from content (file systems allow 255 bytes)


def safe_name(text, fallback: str = "run") -> str:
    """``text`` as one file name: runs of other characters become ``_``, no leading ``.`` or ``_``, at most
    :data:`MAX_NAME_LENGTH` characters; ``fallback`` if nothing is left."""
    name = _UNSAFE.sub("_", str(text)).lstrip("._")[:MAX_NAME_LENGTH].rstrip("_")
    return name or fallback


def bag_files(path: str) -> list:
    """The files of a bag in directory ``path`` (its metadata.yaml and .mcap files; [] for none or no directory)."""
    if not os.path.isdir(path):
        return []
    return sorted(f for f in os.listdir(path) if f == "metadata.yaml" or f.endswith(".mcap"))


def holds_bag(path: str) -> bool:
    """Whether directory ``path`` holds a bag: an output a command must not write into."""
    return bool(bag_files(path))


def confined_path(out_dir: str, file_name: str) -> str:
    """``out_dir/file_name``, refused (OutputPathError) unless it is a plain file name that stays in ``out_dir``."""
    if not file_name or file_name in (".", "..") or os.sep in file_name or (os.altsep and os.altsep in file_name) \
            or "\0" in file_name:
        raise OutputPathError(f"output name {file_name!r}: must be one file name inside {out_dir}")
    path = os.path.join(out_dir, file_name)
    if os.path.dirname(os.path.realpath(path)) != os.path.realpath(out_dir):
        raise OutputPathError(f"{path}: resolves outside {out_dir} (a link?); refusing to write through it")
    return path
