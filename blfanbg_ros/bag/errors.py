"""The one error type of the bag layer (the bottom module: it imports nothing of the package)."""

from __future__ import annotations


class BagError(ValueError):
    """A bag cannot be opened, read or written; the message says why (a ValueError, like ParameterError)."""
