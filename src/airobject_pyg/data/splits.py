"""Video selection shared by the readers: split files, explicit lists, and unions of datasets.

A split file (the format of the authors' ``splits/*.txt`` and of DAVIS ``ImageSets/*.txt``) lists one video name per
line; everything from ``#`` to the end of a line is a comment, and blank lines are ignored.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path

from airobject_pyg.data.video import DatasetError, Video, VideoDataset, fingerprint

Selection = str | os.PathLike | Sequence[str] | None

_SHOWN = 10


def read_video_list(path: str | os.PathLike) -> list[str]:
    """Read a split file.

    Args:
        path: The split file: one video name per line, ``#`` comments, blank lines ignored.

    Returns:
        The video names in file order.

    Raises:
        DatasetError: The file is missing or unreadable, a line holds more than one word, a name is listed twice, or
            the file lists no video. The message names the file and the line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DatasetError(f"video list {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise DatasetError(f"video list {path}: cannot be read as UTF-8 text ({err})") from err
    names: list[str] = []
    first_line: dict[str, int] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        if len(words) > 1:
            raise DatasetError(f"video list {path}, line {number}: expected one video name, got {line.strip()!r}")
        name = words[0]
        if name in first_line:
            raise DatasetError(
                f"video list {path}, line {number}: video {name!r} is listed twice (first on line {first_line[name]})"
            )
        first_line[name] = number
        names.append(name)
    if not names:
        raise DatasetError(f"video list {path}: lists no video")
    return names


def split_name(selection: Selection) -> str | None:
    """The name of a split file's selection (its stem, e.g. ``davis2016_val``), None for any other selection: what
    tells apart two readers of one root (`VideoUnion.part_labels`)."""
    return Path(selection).stem if isinstance(selection, str | os.PathLike) else None


def select(available: Iterable[str], selection: Selection, source: str | os.PathLike) -> list[str]:
    """Choose the videos a reader serves.

    Args:
        available: Every video name the dataset holds.
        selection: ``None`` for all of them (sorted), a split file path (``str`` or path: its order is kept), or a
            sequence of names (its order is kept).
        source: What holds the videos (an annotation file, a dataset root); named in error messages.

    Returns:
        The selected names.

    Raises:
        DatasetError: The split file is bad (see `read_video_list`), a name is listed twice or is not a string, or a
            selected name is not in ``available``; the message names the unknown videos, the split file and
            ``source``.
    """
    known = set(available)
    if selection is None:
        return sorted(known)
    if isinstance(selection, str | os.PathLike):
        names = read_video_list(selection)
        origin = f"video list {Path(selection)}"
    else:
        names = list(selection)
        origin = "the given video list"
        for name in names:
            if not isinstance(name, str):
                raise DatasetError(f"{origin}: video names must be strings, got {name!r} ({type(name).__name__})")
        repeated = sorted(n for n, count in Counter(names).items() if count > 1)
        if repeated:
            raise DatasetError(f"{origin}: videos listed more than once: {', '.join(repeated)}")
    unknown = [n for n in names if n not in known]
    if unknown:
        shown = ", ".join(repr(n) for n in unknown[:_SHOWN])
        more = f" and {len(unknown) - _SHOWN} more" if len(unknown) > _SHOWN else ""
        examples = ", ".join(repr(n) for n in sorted(known)[:_SHOWN])
        raise DatasetError(
            f"{origin} names {len(unknown)} video(s) that {source} does not hold: {shown}{more} "
            f"(it holds {len(known)} videos, e.g. {examples})"
        )
    return names


class VideoUnion:
    """Several datasets read as one, e.g. a benchmark's train and validation sets evaluated together.

    Video names must be unique over the parts. ``root`` is the first part's root.

    Args:
        parts: The datasets, at least one.

    Raises:
        DatasetError: No part is given, or two parts hold a video of the same name.
    """

    def __init__(self, parts: Sequence[VideoDataset]) -> None:
        parts = list(parts)
        if not parts:
            raise DatasetError("VideoUnion: parts is empty, give at least one dataset")
        self.parts = parts
        self.root = Path(parts[0].root)
        self._owner: dict[str, VideoDataset] = {}
        self._names: list[str] = []
        for part in parts:
            for name in part.names():
                if name in self._owner:
                    raise DatasetError(
                        f"VideoUnion: video {name!r} is in both {self._owner[name].root} and {part.root}; "
                        "names must be unique over the parts"
                    )
                self._owner[name] = part
                self._names.append(name)

    def names(self) -> list[str]:
        """The videos of every part, part by part, each in its part's order."""
        return list(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def load(self, name: str) -> Video:
        """Read a video from the part that holds it.

        Raises:
            DatasetError: No part holds ``name``.
        """
        if name not in self._owner:
            roots = ", ".join(str(p.root) for p in self.parts)
            raise DatasetError(f"VideoUnion: no part holds video {name!r} (parts: {roots})")
        return self._owner[name].load(name)

    def part_labels(self) -> list[str]:
        """A name for each part (results by part, ``eval.by_part``): its reader's class, its root's folder and the
        split file it was given (`split_name`), e.g. ``MotsDataset:mots_0005``,
        ``DavisDataset:davis2016_train/davis2016_val``; a name two parts would share is numbered (``...#1``)."""
        labels = []
        for part in self.parts:
            split = getattr(part, "split_name", None)
            labels.append(f"{type(part).__name__}:{Path(part.root).name}" + (f"/{split}" if split else ""))
        return [
            f"{label}#{labels[:i].count(label) + 1}" if labels.count(label) > 1 else label
            for i, label in enumerate(labels)
        ]

    def part_of(self, name: str) -> int:
        """The index of the part that holds a video."""
        if name not in self._owner:
            raise DatasetError(f"VideoUnion: no part holds video {name!r}")
        return next(i for i, part in enumerate(self.parts) if part is self._owner[name])

    def fingerprint(self, name: str) -> str | None:
        """The fingerprint of a video by the part that holds it (None where that part has none)."""
        if name not in self._owner:
            raise DatasetError(f"VideoUnion: no part holds video {name!r}")
        return fingerprint(self._owner[name], name)
