"""ros/shm.py: only files that appeared and that no live process uses are removed.

These tests run beside other ROS tests (the parallel pass), whose processes create Fast DDS and LTTng files in
/dev/shm at any moment: each test hands ``remove_stale_shm`` a set holding its own file only, so it neither
counts nor removes another process's file (with the whole set, it once counted a wait file another worker had
just created, and could have removed a Fast DDS file between its creation and its mapping)."""

import os

from blfanbg_ros.ros import shm


def only(path, files):
    """``files`` (one of shm's sets) narrowed to ``path``: it is in the set only if ``files`` finds it."""
    return lambda: {p for p in files() if p == path}


def test_stale_shm_removal_spares_files_in_use(tmp_path):
    path = f"/dev/shm/fastrtps_blfanbg_bench_test_{os.getpid()}"
    with open(path, "wb") as f:
        f.write(b"x")
        f.flush()
        assert path in shm.shm_files()
        assert shm.remove_stale_shm(set(), only(path, shm.shm_files)) == 0
        assert os.path.exists(path)  # open in this process: kept
    assert shm.remove_stale_shm(set(), only(path, shm.shm_files)) == 1 and not os.path.exists(path)


def test_a_file_there_before_is_not_removed():
    path = f"/dev/shm/fastrtps_blfanbg_before_test_{os.getpid()}"
    with open(path, "wb") as f:
        f.write(b"x")
    try:
        before = {path}
        assert shm.remove_stale_shm(before, only(path, shm.shm_files)) == 0 and os.path.exists(path)
    finally:
        os.unlink(path)


def test_the_tracing_wait_files_are_a_separate_set_under_the_same_rule():
    path = f"/dev/shm/lttng-ust-wait-blfanbg-test-{os.getpid()}"
    with open(path, "wb") as f:
        f.write(b"x")
        f.flush()
        assert path in shm.tracing_wait_files()
        assert path not in shm.shm_files()  # not Fast DDS's: the bringup test's leftover check ignores it
        assert shm.remove_stale_shm(set(), only(path, shm.tracing_wait_files)) == 0 and os.path.exists(path)
        assert path in shm.referenced_shm() and path not in shm.referenced_shm(exiting_pid=os.getpid())
        # the test session's own end: its process is exiting, so its own use does not keep the file
        assert shm.remove_stale_shm(set(), only(path, shm.tracing_wait_files), exiting_pid=os.getpid()) == 1
    assert not os.path.exists(path)
