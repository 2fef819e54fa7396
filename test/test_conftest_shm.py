"""The ros_env fixture's /dev/shm clean-up removes what a test left, never the live files of another run.

It once unlinked every Fast DDS file that appeared during the test, whoever owned it: a `make run` (or
another engineer's test) started meanwhile lost its participant segments, Fast DDS then dropped every
message between its nodes, and lockstep stalled for good (docs/safety.md, Known problems).
"""

from __future__ import annotations

import os

import pytest

import conftest


def run_fixture_teardown(tmp_path):
    """Set the fixture up, then tear it down (no test in between, no process started)."""
    monkeypatch = pytest.MonkeyPatch()
    try:
        fixture = conftest.ros_env.__wrapped__(tmp_path, monkeypatch)
        next(fixture)
        return fixture
    finally:
        monkeypatch.undo()


def test_the_clean_up_spares_a_file_a_live_process_holds_and_removes_a_stale_one(tmp_path):
    live = f"/dev/shm/fastrtps_blfanbg_fixture_live_{os.getpid()}"
    stale = f"/dev/shm/fastrtps_blfanbg_fixture_stale_{os.getpid()}"
    fixture = run_fixture_teardown(tmp_path)
    try:
        with open(live, "wb") as held:  # open here, as a running node holds its segment and lock files
            held.write(b"x")
            held.flush()
            with open(stale, "wb") as gone:  # closed before the teardown: a SIGKILLed node's file
                gone.write(b"x")
            with pytest.raises(StopIteration):
                next(fixture)  # the teardown
            assert os.path.exists(live)
        assert not os.path.exists(stale)
    finally:
        for path in (live, stale):
            if os.path.exists(path):
                os.unlink(path)
