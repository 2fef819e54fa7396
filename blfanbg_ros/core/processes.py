"""Process policies the commands share (no ROS): a child that dies with its parent, stacks on SIGUSR1."""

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


def install_stack_dump(stream=None) -> bool:
    """``kill -USR1 PID`` prints every thread's Python stack to ``stream`` (stderr) and the process runs on.

    For a node or command that looks hung (docs/ros.md, "A node that looks hung"): the main thread's stack
    says whether it is waiting in the executor for work (``spin_once``) or stuck in a callback, and where.
    faulthandler writes from the signal handler itself, so it answers even while the thread is blocked
    inside C++ (the EventsExecutor's wait, a DDS call).  False when ``stream`` has no file descriptor (a
    test's captured stderr): nothing is registered then.
    """
    import faulthandler
    import sys
    try:
        faulthandler.register(signal.SIGUSR1, file=stream if stream is not None else sys.stderr, all_threads=True)
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both of the last two
        return False
    return True
