"""An exclusive lock on a file, across processes, on POSIX and Windows alike."""
from __future__ import annotations

import contextlib
import os
from pathlib import Path


@contextlib.contextmanager
def exclusive(lock_path: Path):
    """Hold an exclusive lock on ``lock_path`` (created if missing) while the block runs:
    ``flock`` on POSIX, ``msvcrt.locking`` (retried until it is free) on Windows. Other
    processes asking for the same lock wait."""
    with open(lock_path, "a+b") as lock:
        if os.name == "nt":
            import msvcrt   # Windows only

            lock.seek(0)
            while True:
                try:
                    msvcrt.locking(lock.fileno(), msvcrt.LK_LOCK, 1)
                    break
                except OSError:   # LK_LOCK gives up after 10 s: the holder is still busy
                    continue
            try:
                yield
            finally:
                lock.seek(0)
                msvcrt.locking(lock.fileno(), msvcrt.LK_UNLCK, 1)
        else:
            import fcntl   # POSIX only

            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)
