"""ros/shm.py: only files that appeared and that no live process uses are removed."""

import os

from blfanbg_ros.ros import shm


def test_stale_shm_removal_spares_files_in_use(tmp_path):
    path = f"/dev/shm/fastrtps_blfanbg_bench_test_{os.getpid()}"
    before = shm.shm_files()
    with open(path, "wb") as f:
        f.write(b"x")
        f.flush()
        shm.remove_stale_shm(before)
        assert os.path.exists(path)  # open in this process: kept
    assert shm.remove_stale_shm(before) >= 1 and not os.path.exists(path)


def test_the_tracing_wait_files_are_a_separate_set_under_the_same_rule():
    path = f"/dev/shm/lttng-ust-wait-blfanbg-test-{os.getpid()}"
    before = shm.tracing_wait_files()
    with open(path, "wb") as f:
        f.write(b"x")
        f.flush()
        assert path not in shm.shm_files()  # not Fast DDS's: the bringup test's leftover check ignores it
        assert shm.remove_stale_shm(before, shm.tracing_wait_files) == 0 and os.path.exists(path)
        assert path in shm.referenced_shm() and path not in shm.referenced_shm(exiting_pid=os.getpid())
    assert shm.remove_stale_shm(before) == 0 and os.path.exists(path)  # the default set leaves it alone
    assert shm.remove_stale_shm(before, shm.tracing_wait_files) == 1 and not os.path.exists(path)
