"""Process policies the commands share (no ROS): a child that dies with its parent."""

from __future__ import annotations

import signal
from typing import Optional


def set_parent_death_signal(sig: int = signal.SIGTERM, parent: Optional[int] = None) -> None:  # pragma: no cover
    """Linux: this process gets ``sig`` when the thread that started it exits, so that a parent killed without
    stopping its children (SIGKILL, a crash) leaves no orphan behind.  Best effort elsewhere.

    Set late (a pool worker sets it once its interpreter has started), it would miss a parent that died
    meanwhile: with ``parent`` (the pid that started us) given, a process whose parent is already another one
    exits at once instead."""
    import os
    try:
        import ctypes
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, sig)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - not Linux: best effort only
        pass
    if parent is not None and os.getppid() != parent:
        os._exit(1)
