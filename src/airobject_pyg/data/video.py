"""The in-memory view every dataset reader gives: a video is ordered frames, a frame is an image and its masks."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np


class DatasetError(ValueError):
    """Bad input data: the message names the file and the problem."""


@dataclass(frozen=True)
class Frame:
    """One video frame.

    Attributes:
        image_path: The frame's image file.
        masks: Object id -> boolean mask ``[H, W]``; objects absent from the frame have no key.
    """

    image_path: Path
    masks: dict[int, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class Video:
    """A video: frames in time order, all of size ``height x width``."""

    name: str
    frames: list[Frame]
    height: int
    width: int

    @property
    def object_ids(self) -> list[int]:
        """Ids of every object that appears in at least one frame, sorted."""
        return sorted({i for f in self.frames for i in f.masks})


class FileStamp(str):
    """A `file_stamp`: the digest of files' paths, sizes and times, which also knows how to digest their bytes.

    `content` is what the feature cache falls back to when the stamp differs: a dataset copied anew (new
    modification times, the same files) keeps its cache, an edited one does not.
    """

    def __new__(cls, stamp: str, paths: tuple[str, ...] = (), extra: str = "") -> FileStamp:  # defaults: pickle
        obj = super().__new__(cls, stamp)
        obj._paths, obj._extra, obj._content = paths, extra, None
        return obj

    def content(self) -> str:
        """A digest of ``extra`` and of each file's bytes in order (names and times left out), read once."""
        if self._content is None:
            digest = hashlib.blake2b(self._extra.encode(), digest_size=20)
            for path in self._paths:
                try:
                    with open(path, "rb") as handle:
                        file_digest = hashlib.blake2b(digest_size=20)
                        while chunk := handle.read(1 << 20):
                            file_digest.update(chunk)
                    digest.update(file_digest.digest())
                except FileNotFoundError:
                    digest.update(b"missing")
            self._content = digest.hexdigest()
        return self._content


def file_stamp(paths: Iterable[str | os.PathLike], extra: str = "") -> FileStamp:
    """A digest of files' paths, sizes and modification times (plus ``extra`` text): it changes when a file is
    edited, replaced, added or removed, without reading the files. A missing file stamps as missing. Its
    `FileStamp.content` digests the files' bytes instead."""
    paths = tuple(str(path) for path in paths)
    digest = hashlib.sha1(extra.encode())
    for path in paths:
        try:
            st = os.stat(path)
            digest.update(f"{path}\t{st.st_size}\t{st.st_mtime_ns}\n".encode())
        except FileNotFoundError:
            digest.update(f"{path}\tmissing\n".encode())
    return FileStamp(digest.hexdigest(), paths, extra)


@runtime_checkable
class VideoDataset(Protocol):
    """What every reader offers: the selected video names and a lazy `load`.

    Readers also offer ``fingerprint(name) -> str``: a cheap digest of what a video is read from (its image and
    annotation files' sizes and modification times, or its entries in a JSON file), which the feature cache
    stores and compares so that an edited dataset is extracted again. A reader without it is cached by name only.
    """

    root: Path

    def names(self) -> list[str]: ...

    def __len__(self) -> int: ...

    def load(self, name: str) -> Video: ...


def fingerprint(dataset: VideoDataset, name: str) -> str | None:
    """A dataset's ``fingerprint(name)`` of a video, or None for a reader that has none."""
    method = getattr(dataset, "fingerprint", None)
    return method(name) if callable(method) else None
