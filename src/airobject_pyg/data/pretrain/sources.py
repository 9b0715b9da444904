"""Real images to pre-train on: COCO instances (pycocotools), any folder of images or videos, frames of a video set.

Each source lists `SourceImage` s: a name (unique within the source, a plain file name) and a lazy ``load()`` that
returns the BGR image and its instance masks, or None where the source has no labels (region proposals then make
the pseudo-objects). `identity()` is what keys the generated views' cache: the source's kind, root and options.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from airobject_pyg.data.images import is_hidden, natural_key, read_image
from airobject_pyg.data.video import DatasetError, Frame, Video, VideoDataset, file_stamp

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")

Masks = dict[int, np.ndarray] | None


def safe_name(text: str) -> str:
    """A plain file name made from any text (path separators and odd characters become ``_``)."""
    return _UNSAFE.sub("_", text).strip("._") or "image"


@dataclass(frozen=True)
class SourceImage:
    """One real image of a source: ``load() -> (BGR uint8 [H, W, 3], masks or None)``."""

    name: str
    load: Callable[[], tuple[np.ndarray, Masks]]


def read_bgr(path: Path) -> np.ndarray:
    """An image file decoded whole as BGR uint8, or a `DatasetError` naming it (`airobject_pyg.data.images`)."""
    return read_image(path, color=True)


class CocoImages:
    """The images of a COCO instances file with their instance masks (the paper's pre-training data).

    Crowd annotations and instances smaller than ``min_area`` pixels are left out; an image none of whose
    instances is kept is skipped.

    Args:
        annotations: The COCO instances JSON.
        images: The folder of its images.
        min_area: Smallest instance kept, in pixels (small objects have too few keypoints for a graph).
        part: ``(index, count)``: keep every ``count``-th kept image from the ``index``-th on (in image-id order), so
            that ``(0, 2)`` and ``(1, 2)`` split one file into disjoint training and validation images; None: all.

    Raises:
        DatasetError: The JSON is missing or not a COCO instances file (the message names the file).
        ValueError: ``part`` is not ``0 <= index < count``.
    """

    def __init__(
        self,
        annotations: str | os.PathLike,
        images: str | os.PathLike,
        min_area: int = 1024,
        part: tuple[int, int] | list[int] | None = None,
    ) -> None:
        from pycocotools.coco import COCO

        self.annotations = Path(annotations)
        self.images = Path(images)
        self.min_area = int(min_area)
        self.part = None if part is None else (int(part[0]), int(part[1]))
        if self.part is not None and not (len(part) == 2 and 0 <= self.part[0] < self.part[1]):
            raise ValueError(f"part must be (index, count) with 0 <= index < count, got {list(part)}")
        if not self.annotations.is_file():
            raise DatasetError(f"COCO annotations {self.annotations}: no such file")
        if not self.images.is_dir():
            raise DatasetError(f"COCO images folder {self.images} does not exist")
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
                self._coco = COCO(str(self.annotations))
        except (ValueError, KeyError, TypeError, AssertionError) as error:
            raise DatasetError(
                f"COCO annotations {self.annotations}: not a COCO instances file ({type(error).__name__}: {error})"
            ) from error
        self.root = self.images

    def identity(self) -> dict:
        identity = {"kind": "coco", "annotations": str(self.annotations.resolve()), "min_area": self.min_area}
        if self.part is not None:  # absent when unset, so that caches made before the option keep their key
            identity["part"] = list(self.part)
        return identity

    def _kept(self, image_id: int) -> list[dict]:
        anns = self._coco.loadAnns(self._coco.getAnnIds(imgIds=[image_id], iscrowd=False))
        return [a for a in anns if a.get("area", 0) >= self.min_area]

    def images_list(self) -> list[SourceImage]:
        out = []
        for image_id in sorted(self._coco.getImgIds()):
            anns = self._kept(image_id)
            if not anns:
                continue
            info = self._coco.loadImgs([image_id])[0]
            out.append(SourceImage(safe_name(f"coco_{Path(info['file_name']).stem}"), self._loader(info, anns)))
        if self.part is not None:
            index, count = self.part
            out = out[index::count]
        return out

    def _loader(self, info: dict, anns: list[dict]) -> Callable[[], tuple[np.ndarray, Masks]]:
        def load() -> tuple[np.ndarray, Masks]:
            image = read_bgr(self.images / info["file_name"])
            if image.shape[:2] != (info["height"], info["width"]):
                raise DatasetError(
                    f"COCO image {info['file_name']} is {image.shape[0]}x{image.shape[1]}, its annotations say "
                    f"{info['height']}x{info['width']}"
                )
            return image, {i + 1: self._coco.annToMask(a).astype(bool) for i, a in enumerate(anns)}

        return load


class ImageFolder:
    """Every image (and every ``every``-th frame of every video) under a folder, unlabelled.

    Args:
        root: The folder (searched recursively; files sorted by path).
        every: Keep every ``every``-th frame of a video.
    """

    def __init__(self, root: str | os.PathLike, every: int = 10) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"image folder {self.root} does not exist")
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.every = int(every)

    def identity(self) -> dict:
        return {"kind": "folder", "root": str(self.root.resolve()), "every": self.every}

    def images_list(self) -> list[SourceImage]:
        files = sorted(
            p
            for p in self.root.rglob("*")
            if p.is_file() and not any(is_hidden(part) for part in p.relative_to(self.root).parts)
        )
        out = []
        for path in files:
            stem = safe_name(str(path.relative_to(self.root).with_suffix("")))
            suffix = path.suffix.lower()
            if suffix in IMAGE_SUFFIXES:
                out.append(SourceImage(stem, lambda p=path: (read_bgr(p), None)))
            elif suffix in VIDEO_SUFFIXES:
                out.extend(self._video_frames(path, stem))
        if not out:
            raise DatasetError(
                f"image folder {self.root} holds no image ({IMAGE_SUFFIXES}) or video ({VIDEO_SUFFIXES})"
            )
        return out

    def _video_frames(self, path: Path, stem: str) -> list[SourceImage]:
        capture = cv2.VideoCapture(str(path))
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        capture.release()
        if count <= 0:
            raise DatasetError(f"video {path}: OpenCV reads no frame from it")
        return [
            SourceImage(f"{stem}_{t:05d}", lambda t=t: (_video_frame(path, t), None))
            for t in range(0, count, self.every)
        ]


def _video_frame(path: Path, index: int) -> np.ndarray:
    capture = cv2.VideoCapture(str(path))
    try:
        capture.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, frame = capture.read()
    finally:
        capture.release()
    if not ok:
        raise DatasetError(f"video {path}: cannot read frame {index}")
    return frame


class VideoFrames:
    """Every ``every``-th frame of a video dataset (e.g. DAVIS) with its masks, or unlabelled.

    Args:
        dataset: Any `VideoDataset`.
        every: Keep every ``every``-th frame of each video.
        use_masks: Use the dataset's masks as the regions; False treats the frames as unlabelled.
    """

    def __init__(self, dataset: VideoDataset, every: int = 4, use_masks: bool = True) -> None:
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.dataset = dataset
        self.every = int(every)
        self.use_masks = bool(use_masks)
        self.root = Path(dataset.root)

    def identity(self) -> dict:
        return {
            "kind": "video_frames",
            "root": str(self.root.resolve()),
            "videos": list(self.dataset.names()),
            "every": self.every,
            "use_masks": self.use_masks,
        }

    def images_list(self) -> list[SourceImage]:
        out = []
        for name in self.dataset.names():
            video = self.dataset.load(name)
            for t in range(0, len(video.frames), self.every):
                frame = video.frames[t]
                masks = dict(frame.masks) if self.use_masks else None
                out.append(
                    SourceImage(safe_name(f"{name}_{t:05d}"), lambda f=frame, m=masks: (read_bgr(f.image_path), m))
                )
        return out


def _images(folder: Path) -> list[Path]:
    """A folder's image files (hidden ones skipped), in natural order of their names: the frames of a video folder."""
    files = (p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not is_hidden(p))
    return sorted(files, key=lambda p: natural_key(p.stem))


class UnlabelledVideos:
    """A `VideoDataset` of unlabelled videos: each sub-folder of images, and each video file, under a folder.

    Frames have no masks (region proposals and optical flow make the pseudo-objects, `FlowTracks`). Frames of a
    video file are decoded into ``<cache>/<name>/`` on first load, since the readers hand out image paths.

    Args:
        root: The folder.
        cache: Where decoded video-file frames go (default ``<root>/.frames``).
    """

    def __init__(self, root: str | os.PathLike, cache: str | os.PathLike | None = None) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"video folder {self.root} does not exist")
        self.cache = Path(cache) if cache is not None else self.root / ".frames"
        self._videos: dict[str, Path] = {}
        for path in sorted(self.root.iterdir()):
            if is_hidden(path):
                continue
            if path.is_dir() and _images(path):
                self._videos[safe_name(path.name)] = path
            elif path.is_file() and path.suffix.lower() in VIDEO_SUFFIXES:
                self._videos[safe_name(path.stem)] = path
        if not self._videos:
            raise DatasetError(f"video folder {self.root} holds no image folder and no video file")

    def names(self) -> list[str]:
        return list(self._videos)

    def __len__(self) -> int:
        return len(self._videos)

    def load(self, name: str) -> Video:
        if name not in self._videos:
            raise DatasetError(f"video folder {self.root} has no video {name!r}")
        path = self._videos[name]
        files = _images(path) if path.is_dir() else self._decode(name, path)
        first = read_bgr(files[0])
        return Video(name, [Frame(f) for f in files], first.shape[0], first.shape[1])

    def fingerprint(self, name: str) -> str:
        """`airobject_pyg.data.video.file_stamp` of the video's image files, or of its video file."""
        if name not in self._videos:
            raise DatasetError(f"video folder {self.root} has no video {name!r}")
        path = self._videos[name]
        return file_stamp(_images(path) if path.is_dir() else [path])

    def _decode(self, name: str, path: Path) -> list[Path]:
        folder = self.cache / name
        done = folder / "done"
        if not done.is_file():
            folder.mkdir(parents=True, exist_ok=True)
            capture = cv2.VideoCapture(str(path))
            t = 0
            while True:
                ok, frame = capture.read()
                if not ok:
                    break
                cv2.imwrite(str(folder / f"{t:05d}.jpg"), frame, [cv2.IMWRITE_JPEG_QUALITY, 95])
                t += 1
            capture.release()
            if t == 0:
                raise DatasetError(f"video {path}: OpenCV reads no frame from it")
            done.write_text(f"{t}\n")
        return _images(folder)
