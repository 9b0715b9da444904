"""Atomic file writes: every cache, result and checkpoint file of the package goes through `atomic_write`."""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

STALE_TMP_SECONDS = 3600.0
"""A temporary file of `atomic_write` untouched for this long is a leftover of a killed process (a live writer
touches its file as it writes), and the next write of the same destination removes it."""


def _umask() -> int:
    # os.umask can only be read by setting it; set it straight back (a race only with other threads doing the same).
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _remove_leftovers(path: Path) -> None:
    """Remove temporary files of earlier writes of ``path`` whose writer is gone (see `STALE_TMP_SECONDS`)."""
    now = time.time()
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        with contextlib.suppress(OSError):
            if now - tmp.stat().st_mtime > STALE_TMP_SECONDS:
                tmp.unlink()


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Write a file through ``write(binary file)`` into a temporary file beside it, then ``os.replace`` it.

    A reader never sees a half-written file, and a failed write leaves any previous file untouched (the temporary
    file is removed). The file gets the mode a plain ``open`` would give (``0o666`` less the umask), not the
    owner-only ``0o600`` of `tempfile.mkstemp`, so a shared cache or results folder stays readable by others.
    Leftover temporary files of this destination from killed writers are removed first.

    Args:
        path: Destination file; its directory is created if missing.
        write: Called with the open temporary file.

    Returns:
        The destination path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_leftovers(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
