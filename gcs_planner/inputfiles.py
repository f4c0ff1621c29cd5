"""Bounded reads of input files (maps, plan files, request files).

An input path must name a regular file no larger than a limit: a FIFO would block the reader
forever, ``/dev/zero`` would be read until memory runs out, and a multi-gigabyte "map" is not
one.  :func:`read_input_bytes` checks the file type before opening (without blocking: FIFOs are
opened non-blocking) and never reads more than the limit plus one byte.
"""

from __future__ import annotations

import os
import stat
from os import PathLike

#: Largest input file read by default (a city map of a few hundred thousand buildings fits).
MAX_INPUT_BYTES = 256 * 1024 * 1024


def read_input_bytes(path: str | PathLike, *, max_bytes: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``.

    Raises
    ------
    OSError
        The file cannot be opened or read, is not a regular file (``strerror`` says so), or is
        larger than ``max_bytes``.  Callers turn it into their own input error.
    """
    fd = os.open(os.fspath(path), os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a directory" if stat.S_ISDIR(st.st_mode) else
                    "a FIFO" if stat.S_ISFIFO(st.st_mode) else
                    "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
                    "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise OSError(0, f"not a regular file ({kind})", os.fspath(path))
        if st.st_size > max_bytes:
            raise OSError(0, f"file of {st.st_size} bytes is larger than the {max_bytes}-byte "
                          "limit", os.fspath(path))
        chunks = []
        total = 0
        while total <= max_bytes:
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > max_bytes:
            raise OSError(0, f"file is larger than the {max_bytes}-byte limit", os.fspath(path))
        return b"".join(chunks)
    finally:
        os.close(fd)


__all__ = ["MAX_INPUT_BYTES", "read_input_bytes"]
