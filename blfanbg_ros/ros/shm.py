"""Fast DDS shared-memory files under /dev/shm: which exist, which a live process uses, and removing the rest.

Fast DDS leaves its segment and lock files behind when a participant dies without cleaning up.  Removing
only files that no live process maps or holds open is the one safe rule: unlinking a live segment makes
the peer's watchdog unmap it, and every later message between the two is dropped without a word (the
lockstep stall of session 6).  Used by ``blfanbg bench`` and the test fixtures; plain /proc reading, no ROS.
"""

from __future__ import annotations

import glob
import os


def shm_files() -> set:
    return set(glob.glob("/dev/shm/fastrtps_*") + glob.glob("/dev/shm/sem.fastrtps_*")
               + glob.glob("/dev/shm/fast_datasharing*"))


def tracing_wait_files() -> set:
    """LTTng-UST's two wait files (``lttng-ust-wait-<abi>`` and ``-<abi>-<uid>``).

    The ROS wheels link liblttng-ust (ros2_tracing's tracepoints); every process that imports rclpy creates
    these files on load, maps them while it lives and never removes them, by LTTng's design (they are how a
    session daemon started later wakes the process).  They are not Fast DDS's and stay one pair per user, so
    ``shm_files`` leaves them out; the test session removes them at its end by the same rule, its own
    mapping aside (several test modules import rclpy in the session's process)."""
    return set(glob.glob("/dev/shm/lttng-ust-wait-*"))


def referenced_shm(exiting_pid: int = 0) -> set:
    """Paths under /dev/shm that some live process maps or has open (``exiting_pid``'s own do not count).

    Per process the open files are read before the mappings.  A process that makes a segment opens it,
    maps it and may then close it; read in the other order, a scan that saw the mappings just before the
    mmap and the descriptors just after the close would miss a live file (and its removal would stall
    that process's peers).  In this order a closed descriptor means the mapping already exists.
    """
    used = set()
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == exiting_pid:
            continue
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                try:
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                except OSError:
                    continue
                if target.startswith("/dev/shm/"):
                    used.add(target)
        except OSError:
            pass
        try:
            with open(f"/proc/{pid}/maps", "r", encoding="utf-8", errors="replace") as f:
                for line in f:
                    i = line.find("/dev/shm/")
                    if i >= 0:
                        used.add(line[i:].strip().replace(" (deleted)", ""))
        except OSError:
            pass
    return used


def remove_stale_shm(before: set, files=shm_files, exiting_pid: int = 0) -> int:
    """Remove the files (``files()``: Fast DDS's by default) that appeared since ``before`` and that no live
    process uses, not counting ``exiting_pid`` (a process about to exit, e.g. the test session that imported
    rclpy itself)."""
    new = files() - before
    if not new:
        return 0
    used = referenced_shm(exiting_pid)
    removed = 0
    for path in new - used:
        try:
            os.unlink(path)
            removed += 1
        except OSError:
            pass
    return removed
