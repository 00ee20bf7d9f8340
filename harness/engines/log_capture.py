"""What a C or C++ engine (libcosim, ecos) prints while it runs, captured at the file
descriptors.

Such engines write FMU log messages from native code to the process's stdout, where
Python's ``sys.stdout`` cannot see them: :class:`StreamCapture` points the descriptors 1
and 2 at temporary files for the duration of a run, lets the caller read what arrived so
far (:meth:`StreamCapture.poll`, e.g. after every step), and at exit passes the lines on
to the real streams (all of them, or those ``keep`` accepts).
"""
from __future__ import annotations

import ctypes
import functools
import os
import sys
import tempfile
from typing import Callable, Optional


@functools.lru_cache(maxsize=None)
def _c_fflush():
    """The C library's ``fflush``, or None where its symbols cannot be reached (not a POSIX host)."""
    try:
        return ctypes.CDLL(None).fflush
    except (OSError, AttributeError, TypeError):
        return None


def _flush_c_streams() -> None:
    """Flush the C library's stdio buffers (the engine's printf output) into the descriptors."""
    fflush = _c_fflush()
    if fflush is not None:
        fflush(None)


class StreamCapture:
    """Redirect descriptors 1 and 2 while the ``with`` block runs.

    Parameters
    ----------
    keep : callable, optional
        ``keep(line) -> bool``: which captured lines are written to the real streams at
        exit (default: all, unchanged).

    Attributes
    ----------
    captured : list of str
        Every complete line read so far, stdout's and stderr's.
    """

    def __init__(self, keep: Optional[Callable[[str], bool]] = None):
        self.keep = keep
        self.captured = []
        self._targets = []  # (fd, stream, saved descriptor, temporary file, bytes read, lines read)

    def __enter__(self):
        _flush_c_streams()
        for fd, stream in ((1, sys.stdout), (2, sys.stderr)):
            stream.flush()
            tmp = tempfile.TemporaryFile(mode="w+b")
            self._targets.append([fd, stream, os.dup(fd), tmp, 0, []])
            os.dup2(tmp.fileno(), fd)
        return self

    def _read(self, final: bool) -> list:
        new = []
        for target in self._targets:
            tmp, done = target[3], target[4]
            size = os.fstat(tmp.fileno()).st_size
            if size == done:
                continue
            # pread: the descriptor shares the file offset with the engine's writes
            data = os.pread(tmp.fileno(), size - done, done)
            end = len(data) if final else data.rfind(b"\n") + 1  # complete lines only, until the end
            target[4] = done + end
            lines = [line for line in data[:end].decode("utf-8", "replace").splitlines() if line]
            target[5] += lines
            new += lines
        self.captured += new
        return new

    def poll(self, flush: bool = True) -> list:
        """The complete lines printed since the previous call. ``flush=False`` skips
        flushing the C library's buffers first: enough for a logger that flushes every
        line itself (ecos' does), and cheaper when called after every step."""
        if flush:
            _flush_c_streams()
        return self._read(final=False)

    def __exit__(self, *exc):
        _flush_c_streams()
        self._read(final=True)
        for fd, stream, saved, tmp, _, lines in self._targets:
            stream.flush()
            os.dup2(saved, fd)
            os.close(saved)
            tmp.close()
            shown = [line for line in lines if self.keep is None or self.keep(line)]
            if shown:
                stream.write("\n".join(shown) + "\n")
                stream.flush()
        self._targets = []
        return False
