"""MAP/.lock (core.io.mapdir.lock): fcntl.flock, exclusive for a writer and shared for readers, never waiting.
flock locks belong to an open file description, so a second open() of the same file in this process
conflicts with the first exactly as another process would."""
from __future__ import annotations

import io
import os
import socket
import stat
import subprocess

import pytest

from semloc.core.errors import SemlocError
from semloc.core.io.mapdir import lock


@pytest.fixture(autouse=True)
def held(monkeypatch) -> set:
    """A HELD set of this test's own (the fork hook and flock use the module's global)."""
    fds: set[int] = set()
    monkeypatch.setattr(lock, "HELD", fds)
    return fds


def _open_fds() -> set[str]:
    return set(os.listdir("/proc/self/fd"))


def _builder_line(pid: int, host: str | None = None) -> str:
    """What MapDir.lock writes into MAP/.lock."""
    return f"semloc pid {pid} on {host or socket.gethostname()} since 2024-05-01 12:00:00"


def _dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()                              # reaped: no process has this pid (until the kernel reuses it)
    return p.pid


def test_an_exclusive_lock_refuses_a_second_one_naming_the_builder_and_the_advice(tmp_path, held):
    line = _builder_line(os.getpid())
    (tmp_path / ".lock").write_text(line + "\n")
    fh = lock.flock(tmp_path, False, "wait for it")
    try:
        assert held == {fh.fileno()}
        before = _open_fds()
        with pytest.raises(SemlocError) as exc:
            lock.flock(tmp_path, False, "wait for it")
        assert str(exc.value) == f"{tmp_path} is being built by {line}; wait for it"
        with pytest.raises(SemlocError, match="is being built by semloc pid"):
            lock.flock(tmp_path, True, "localize later")      # and no reader while it writes
        assert _open_fds() == before and held == {fh.fileno()}    # the refused tries closed their file
    finally:
        fh.close()
    lock.flock(tmp_path, False, "").close()                    # closing the file released it


def test_shared_locks_let_each_other_through_and_keep_a_writer_out(tmp_path, held):
    a = lock.flock(tmp_path, True, "")
    b = lock.flock(tmp_path, True, "")
    try:
        assert held == {a.fileno(), b.fileno()} and a.fileno() != b.fileno()
        with pytest.raises(SemlocError) as exc:
            lock.flock(tmp_path, False, "wait until it finishes")
        assert str(exc.value) == f"{tmp_path} is being read by a semloc localize or compare; wait until it finishes"
        a.close()
        with pytest.raises(SemlocError, match="being read"):   # one reader left is enough
            lock.flock(tmp_path, False, "")
    finally:
        a.close()
        b.close()
    lock.flock(tmp_path, False, "").close()


def test_the_lock_file_is_created_and_what_it_says_is_kept(tmp_path):
    fh = lock.flock(tmp_path, False, "")
    fh.close()
    assert (tmp_path / ".lock").read_bytes() == b""
    (tmp_path / ".lock").write_text("semloc pid 1 on h since x\n")
    lock.flock(tmp_path, True, "").close()                      # opened for append: not truncated
    assert (tmp_path / ".lock").read_text() == "semloc pid 1 on h since x\n"


@pytest.mark.parametrize("text, who", [
    (lambda: _builder_line(os.getpid()), "built"),                     # a live process on this machine
    (lambda: _builder_line(_dead_pid()), "read"),                      # a writer that ended left its line
    (lambda: _builder_line(_dead_pid(), "other-host.invalid"), "built"),   # another machine: its pid cannot be checked
    (lambda: "", "read"),                                              # readers write nothing
    (lambda: "semloc pid twelve on " + socket.gethostname(), "read"),
    (lambda: "garbage", "read"),
], ids=["live-here", "dead-here", "other-host", "empty", "pid-not-a-number", "garbage"])
def test_holder_tells_a_live_builder_from_readers(text, who):
    line = text()
    fh = io.StringIO()
    fh.write(line + "\n")                 # positioned at the end: holder reads from the start
    got = lock.holder(fh)
    assert got == (f"being built by {line}" if who == "built" else "being read by a semloc localize or compare")


def test_letting_go_after_a_fork_points_the_descriptor_at_dev_null_and_frees_the_lock(tmp_path, held):
    fh = lock.flock(tmp_path, False, "")
    fd = fh.fileno()
    try:
        lock._let_go_of_locks()
        assert held == set()
        st, null = os.fstat(fd), os.stat(os.devnull)         # the number stays taken (nothing reuses it) ...
        assert stat.S_ISCHR(st.st_mode) and st.st_rdev == null.st_rdev
        lock.flock(tmp_path, False, "").close()            # ... and the lock is gone with the file it was on
    finally:
        fh.close()
    lock._let_go_of_locks()                                 # nothing held: nothing to do
    assert held == set()


def test_a_forked_child_lets_go_of_its_copy_and_the_parent_keeps_the_lock(tmp_path, held):
    """The fork hook runs in the child: its copy of the descriptor is /dev/null, while the parent still holds
    the lock; once the parent closes its file, the map is free although the child lives on."""
    fh = lock.flock(tmp_path, False, "")
    fd = fh.fileno()
    report_r, report_w = os.pipe()
    go_r, go_w = os.pipe()
    pid = os.fork()
    if pid == 0:                                            # the child: report, then wait for the parent
        code = 1
        try:
            st = os.fstat(fd)
            code = 0 if (not lock.HELD and stat.S_ISCHR(st.st_mode) and st.st_rdev == os.stat(os.devnull).st_rdev) else 2
            os.write(report_w, bytes([code]))
            os.read(go_r, 1)
        finally:
            os._exit(code)
    try:
        os.close(report_w)
        os.close(go_r)
        assert os.read(report_r, 1) == b"\0"               # the child saw HELD empty and its fd on /dev/null
        assert held == {fd}                                 # the parent's own bookkeeping is untouched
        with pytest.raises(SemlocError):
            lock.flock(tmp_path, False, "")                 # the parent still holds it
        fh.close()
        lock.flock(tmp_path, False, "").close()             # the living child holds nothing
    finally:
        fh.close()
        os.write(go_w, b"x")
        os.close(go_w)
        os.close(report_r)
        _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
