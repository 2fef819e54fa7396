"""The errors of the bag layer (the bottom module: it imports nothing of the package).

Each is one line naming the file (or field) and the rule, and a ValueError like ParameterError.
"""

from __future__ import annotations

import os
from typing import Optional


class BagError(ValueError):
    """A bag cannot be opened, read or written; the message says why (a ValueError, like ParameterError)."""


class BagDamagedError(BagError):
    """A bag's file fails an integrity check: ``FILE: WHAT at byte N; run `blfanbg bag recover DIR```."""

    def __init__(self, file_path: str, offset: Optional[int], what: str) -> None:
        self.file_path, self.offset, self.what = file_path, offset, what
        where = "" if offset is None else f" (at byte {offset})"
        bag_dir = os.path.dirname(file_path) or "."
        super().__init__(f"{file_path}: {what}{where}; the bag is damaged: run `blfanbg bag recover {bag_dir}`")


class OutputPathError(BagError):
    """An output path (``--out``, or a file name taken from a bag's content) is unusable or leaves its directory."""


class MessageTypeError(BagError):
    """A bag names a message type that may not be imported (not ``pkg/msg/Type`` of a known message package)."""
