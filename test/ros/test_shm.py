"""ros/shm.py: only Fast DDS files that no live process uses are removed."""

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
