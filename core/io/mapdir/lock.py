"""MAP/.lock: one build-map writes a map at a time and no localize reads it meanwhile (fcntl.flock,
exclusive for the writer, shared for readers; the kernel releases it however the process ends)."""
from __future__ import annotations

import os
from pathlib import Path

from semloc.core.errors import SemlocError

#: descriptors of MAP/.lock files this process holds locked. A forked worker (core.executors) shares their
#: open file: it lets go of its copy, so the lock goes with this process, not with a worker that outlives it
#: (a worker's fd is pointed at /dev/null, not closed: its number stays taken, nothing reuses it).
HELD: set[int] = set()


def _let_go_of_locks() -> None:
    if HELD:
        null = os.open(os.devnull, os.O_RDONLY)
        for fd in HELD:
            os.dup2(null, fd)
        os.close(null)
        HELD.clear()


os.register_at_fork(after_in_child=_let_go_of_locks)

def holder(fh) -> str:
    """Who holds the lock, from what the writer wrote into MAP/.lock: a live builder, or readers."""
    import socket

    fh.seek(0)
    who = fh.read().strip()
    try:
        words = who.split()
        if words[4] != socket.gethostname():
            return f"being built by {who}"   # another machine (shared disk): its pid cannot be checked here
        os.kill(int(words[2]), 0)     # a writer that ended leaves its line; only a live one counts
        return f"being built by {who}"
    except (IndexError, ValueError, ProcessLookupError, PermissionError):
        return "being read by a semloc localize or compare"


def flock(path: Path, shared: bool, advice: str):
    """MAP/.lock opened and flock'ed (shared or exclusive, never waiting); held until the file is closed.
    A lock held the other way is an error naming its holder and `advice`."""
    import fcntl

    fh = open(path / ".lock", "a+")
    try:
        fcntl.flock(fh, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
    except BlockingIOError:
        who = holder(fh)
        fh.close()
        raise SemlocError(f"{path} is {who}; {advice}") from None
    HELD.add(fh.fileno())
    return fh
