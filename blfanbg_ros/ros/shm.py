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


def referenced_shm() -> set:
    """Paths under /dev/shm that some live process maps or has open."""
    used = set()
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/maps", "r", encoding="utf-8", errors="replace") as f:
                for line in f:
                    i = line.find("/dev/shm/")
                    if i >= 0:
                        used.add(line[i:].strip().replace(" (deleted)", ""))
        except OSError:
            pass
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
    return used


def remove_stale_shm(before: set) -> int:
    """Remove Fast DDS files that appeared since ``before`` and that no live process uses."""
    new = shm_files() - before
    if not new:
        return 0
    used = referenced_shm()
    removed = 0
    for path in new - used:
        try:
            os.unlink(path)
            removed += 1
        except OSError:
            pass
    return removed
