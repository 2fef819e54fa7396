"""core.processes: the SIGUSR1 stack dump every command and node registers."""

import io
import os
import signal
import time

import faulthandler

from blfanbg_ros.core.processes import install_stack_dump


def test_sigusr1_writes_every_threads_stack_and_the_process_runs_on(tmp_path):
    path = tmp_path / "stacks.txt"
    with open(path, "w") as stream:
        try:
            assert install_stack_dump(stream)
            os.kill(os.getpid(), signal.SIGUSR1)
            time.sleep(0.05)  # the handler runs in this thread at once; the sleep only gives it a bytecode boundary
        finally:
            faulthandler.unregister(signal.SIGUSR1)
    text = path.read_text()
    assert "Current thread" in text and "test_sigusr1_writes_every_threads_stack" in text


def test_a_stream_without_a_file_descriptor_registers_nothing():
    """A test's captured stderr has no fileno: refused quietly, not a crash of the command being tested."""
    faulthandler.unregister(signal.SIGUSR1)  # an in-process `blfanbg` command earlier in this worker may have
    assert install_stack_dump(io.StringIO()) is False
    assert faulthandler.unregister(signal.SIGUSR1) is False  # nothing was registered
