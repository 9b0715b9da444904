"""Atomic file writes: every cache, result and checkpoint file of the package goes through `atomic_write`, and
writers that must open a file by name (OpenCV's video writer) through `atomic_path`.

Temporary files are named ``.<name>.<random>.tmp`` (``.<name>.<random>.tmp<suffix>`` for `atomic_path`) beside
their destination ``<name>``, are removed when their write fails, and are found by `leftovers`."""

from __future__ import annotations

import contextlib
import glob
import hashlib
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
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


def leftovers(path: str | os.PathLike) -> list[Path]:
    """The temporary files of earlier writes of ``path`` (`atomic_write`, `atomic_path`) still beside it."""
    path = Path(path)
    return sorted(path.parent.glob(f".{glob.escape(path.name)}.*.tmp*"))


def _remove_leftovers(path: Path) -> None:
    """Remove temporary files of earlier writes of ``path`` whose writer is gone (see `STALE_TMP_SECONDS`)."""
    now = time.time()
    for tmp in leftovers(path):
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


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """`atomic_write` for writers that open a file by name: a temporary path beside ``path`` to write to, moved
    into place when the block ends and removed when it raises (``KeyboardInterrupt`` included).

    Args:
        path: Destination file; its directory is created if missing.
        suffix: Ending of the temporary name, for writers that choose the format by it (``".mp4"``).

    Yields:
        The temporary path (an empty file; the writer replaces it). The destination gets the umask's mode.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_leftovers(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{suffix}")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def file_sha1(path: str | os.PathLike) -> str:
    """The SHA-1 of a file's bytes (hex): what identifies a checkpoint wherever it is copied."""
    digest = hashlib.sha1()
    with Path(path).open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def remove_outputs(paths: list[Path]) -> None:
    """Remove files and folders (a run's outputs); those already gone are skipped."""
    for path in paths:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
