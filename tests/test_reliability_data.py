"""Bad data and shared caches (issue 10): truncated images, edited datasets, null splits, hidden files, file modes,
leftover temporary files and two extractions of one dataset."""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from filelock import FileLock
from hydra import compose, initialize_config_dir

from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.data.images import read_image, truncation
from airobject_pyg.data.pretrain.dataset import write_frame
from airobject_pyg.data.video import DatasetError
from airobject_pyg.data.ytvis import YTVISDataset
from airobject_pyg.features import FeatureCache
from airobject_pyg.features.opencv import SIFT
from airobject_pyg.io import STALE_TMP_SECONDS, atomic_path, atomic_write, leftovers
from airobject_pyg.pipeline import extract_splits

CONF = Path(__file__).resolve().parents[1] / "src" / "airobject_pyg" / "conf"
H, W = 96, 128


def textured(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (H // 8, W // 8, 3), dtype=np.uint8)
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)


def boxes(num_objects: int) -> dict[int, np.ndarray]:
    """``num_objects`` side-by-side rectangles, ids 1.."""
    masks = {}
    for i in range(num_objects):
        mask = np.zeros((H, W), bool)
        mask[10:86, 4 + i * (W // num_objects) : (i + 1) * (W // num_objects) - 4] = True
        masks[i + 1] = mask
    return masks


def davis_layout(root: Path, videos=("v0", "v1"), frames: int = 5, objects: int = 1) -> Path:
    for v, name in enumerate(videos):
        for t in range(frames):
            write_frame(root, name, t, textured(10 * v + t), boxes(objects))
    return root


def test_a_truncated_jpeg_is_an_error_naming_the_file(tmp_path):
    root = davis_layout(tmp_path / "davis")
    path = root / "JPEGImages" / "v0" / "00002.jpg"
    data = path.read_bytes()
    assert truncation(path) is None
    path.write_bytes(data[: len(data) // 2])
    assert cv2.imread(str(path)) is not None  # what OpenCV alone gives: a half-grey frame, no error
    with pytest.raises(DatasetError, match=r"v0/00002\.jpg: it is a truncated JPEG"):
        read_image(path)
    cache = FeatureCache(tmp_path / "cache", SIFT(), "davis")
    with pytest.raises(DatasetError, match=r"v0/00002\.jpg: it is a truncated JPEG"):
        cache.extract(DavisDataset(root), progress=False)


def test_a_truncated_png_and_padded_jpeg(tmp_path):
    image = textured(0)
    cv2.imwrite(str(tmp_path / "a.png"), image)
    data = (tmp_path / "a.png").read_bytes()
    (tmp_path / "a.png").write_bytes(data[:-20])
    with pytest.raises(DatasetError, match=r"a\.png: it is a truncated PNG"):
        read_image(tmp_path / "a.png")
    cv2.imwrite(str(tmp_path / "b.jpg"), image)
    with (tmp_path / "b.jpg").open("ab") as handle:  # some writers pad after the end marker: still whole
        handle.write(b"\0" * 100)
    assert read_image(tmp_path / "b.jpg", color=True).shape == (H, W, 3)


def test_bad_frames_skip_extracts_the_rest_and_counts(tmp_path):
    root = davis_layout(tmp_path / "davis")
    path = root / "JPEGImages" / "v1" / "00003.jpg"
    path.write_bytes(path.read_bytes()[:2000])  # the header reads, the picture is cut
    cache = FeatureCache(tmp_path / "cache", SIFT(), "davis", bad_frames="skip")
    with pytest.warns(UserWarning, match=r"v1/00003\.jpg: it is a truncated JPEG.*skipped"):
        stats = cache.extract(DavisDataset(root), progress=False)
    assert stats.bad_frames == 1 and stats.frames == 10
    frames = cache.load("v1").frames
    assert frames[3] == {} and all(1 in f and len(f[1]) > 0 for i, f in enumerate(frames) if i != 3)
    with pytest.raises(ValueError, match="bad_frames must be one of"):
        FeatureCache(tmp_path / "cache", SIFT(), "davis", bad_frames="ignore")


def test_edited_masks_are_extracted_again(tmp_path):
    root = davis_layout(tmp_path / "davis")
    dataset = DavisDataset(root)
    cache = FeatureCache.for_dataset(tmp_path / "cache", SIFT(), "davis", dataset)
    cache.extract(dataset, progress=False)
    assert sorted(cache.load("v0").frames[0]) == [1]
    for t in range(5):  # the user re-annotates v0 with three objects; v1 is untouched
        write_frame(root, "v0", t, textured(t), boxes(3))
    stats = cache.extract(DavisDataset(root), progress=False)
    assert stats.stale == 1 and stats.cached == 1 and stats.frames == 5
    assert all(sorted(f) == [1, 2, 3] for f in cache.load("v0").frames)
    (root / "JPEGImages" / "v1" / "00004.jpg").unlink()  # a frame removed: v1 changes too
    (root / "Annotations" / "v1" / "00004.png").unlink()
    stats = cache.extract(DavisDataset(root), progress=False)
    assert stats.stale == 1 and len(cache.load("v1").frames) == 4


def test_a_dataset_copied_anew_keeps_its_cache_and_an_edit_of_the_same_size_does_not(tmp_path):
    """New modification times on the same bytes (a dataset copied again, as ../shared is at every session) and
    the same files by another path keep the cache: the stamps differ, the files' content digests agree, and the
    file takes the new stamp. An image rewritten with other bytes of the same size, and an older file without a
    content digest, are extracted again."""
    import pickle

    from airobject_pyg.data.video import FileStamp

    root = davis_layout(tmp_path / "davis")
    cache = FeatureCache.for_dataset(tmp_path / "cache", SIFT(), "davis", DavisDataset(root))
    cache.extract(DavisDataset(root), progress=False)
    before = cache.load("v0").frames
    later = time.time() + 3600
    for path in root.rglob("*.*"):
        os.utime(path, (later, later))
    stamp = DavisDataset(root).fingerprint("v0")
    assert isinstance(stamp, FileStamp) and not cache.has("v0", str(stamp))  # the stamp alone: stale
    assert pickle.loads(pickle.dumps(stamp)) == stamp  # it travels to DataLoader workers as the string
    stats = cache.extract(DavisDataset(root), progress=False)
    assert stats.cached == 2 and stats.stale == 0 and stats.frames == 0
    assert [sorted(f) for f in cache.load("v0").frames] == [sorted(f) for f in before]
    assert cache.has("v0", str(DavisDataset(root).fingerprint("v0")))  # restamped: the next run reads no bytes
    other = tmp_path / "clone" / ".." / "davis_link"  # the same files by another path (a second clone's ../shared)
    (tmp_path / "clone").mkdir()
    (tmp_path / "davis_link").symlink_to(root)
    stats = FeatureCache.for_dataset(tmp_path / "cache", SIFT(), "davis", DavisDataset(other)).extract(
        DavisDataset(other), progress=False
    )
    assert stats.cached == 2 and stats.frames == 0
    image = root / "JPEGImages" / "v1" / "00002.jpg"
    data = bytearray(image.read_bytes())
    data[len(data) // 2] ^= 0xFF  # other bytes, the same size: found by the content digest
    image.write_bytes(bytes(data))
    os.utime(image, (later, later))
    stats = cache.extract(DavisDataset(root), progress=False)
    assert stats.stale == 1 and stats.cached == 1
    with np.load(cache.path("v0")) as npz:  # a file from before the content digest: the stamp decides, as it did
        arrays = {key: npz[key] for key in npz.files if key != "source_content"}
        arrays["source"] = np.array("an older stamp")
    np.savez(cache.path("v0"), **arrays)
    assert not cache.has("v0", DavisDataset(root).fingerprint("v0"))


def test_an_edited_json_video_is_extracted_again_alone(tmp_path):
    root = ytvis_layout(tmp_path / "yt")
    dataset = YTVISDataset(root / "train.json", root / "train" / "JPEGImages")
    cache = FeatureCache.for_dataset(tmp_path / "cache", SIFT(), "yt", dataset)
    cache.extract(dataset, progress=False)
    data = json.loads((root / "train.json").read_text())
    data["annotations"] = [a for a in data["annotations"] if not (a["video_id"] == 1 and a["id"] == 12)]
    (root / "train.json").write_text(json.dumps(data))
    stats = cache.extract(YTVISDataset(root / "train.json", root / "train" / "JPEGImages"), progress=False)
    assert stats.stale == 1 and stats.cached == 1
    assert sorted(cache.load("b").frames[0]) == [11]


def ytvis_layout(root: Path) -> Path:
    """A YouTube-VIS folder: train.json, train/JPEGImages/{a,b}, splits/{train,test}.txt (as conf/data/ytvis)."""
    from pycocotools import mask as mask_util

    videos, annotations = [], []
    for vid, name in enumerate(("a", "b")):
        folder = root / "train" / "JPEGImages" / name
        folder.mkdir(parents=True)
        files = []
        for t in range(5):
            cv2.imwrite(str(folder / f"{t:05d}.jpg"), textured(10 * vid + t))
            files.append(f"{name}/{t:05d}.jpg")
        videos.append({"id": vid, "file_names": files, "height": H, "width": W, "length": 5})
        for obj, mask in boxes(2).items():
            rle = mask_util.encode(np.asfortranarray(mask.astype(np.uint8)))
            rle["counts"] = rle["counts"].decode()
            annotations.append({"id": 10 * vid + obj, "video_id": vid, "category_id": 1, "segmentations": [rle] * 5})
    (root / "train.json").write_text(json.dumps({"videos": videos, "annotations": annotations, "categories": []}))
    (root / "splits").mkdir()
    (root / "splits" / "train.txt").write_text("a\n")
    (root / "splits" / "test.txt").write_text("b\n")
    return root


def test_extract_of_ytvis_skips_its_null_val_split(tmp_path):
    root = ytvis_layout(tmp_path / "yt")
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(
            config_name="extract", overrides=["data=ytvis", f"data.root={root}", f"paths.cache_dir={tmp_path}"]
        )
    assert cfg.data.splits.val is None
    results = extract_splits(cfg, progress=False)
    assert sorted(results) == ["test", "train"] and results["train"].frames == 5 and results["test"].frames == 5


def test_hidden_entries_are_skipped_and_gaps_logged(tmp_path, caplog):
    root = davis_layout(tmp_path / "davis", videos=("v0",))
    (root / "JPEGImages" / ".ipynb_checkpoints").mkdir()
    (root / "JPEGImages" / "v0" / "._00000.jpg").write_bytes(b"\0\5\26\7 macOS resource fork")
    (root / "Annotations" / "v0" / "._00000.png").write_bytes(b"junk")
    dataset = DavisDataset(root)
    assert dataset.names() == ["v0"]
    assert len(dataset.load("v0").frames) == 5
    (root / "Annotations" / "v0" / "00002.png").unlink()
    with caplog.at_level(logging.WARNING, logger="airobject_pyg.data.davis"):
        video = dataset.load("v0")
    assert video.frames[2].masks == {}
    assert "1 of 5 frames between annotated ones have no annotation PNG (first: 00002.png)" in caplog.text


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_follow_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        path = atomic_write(tmp_path / "results.json", lambda f: f.write(b"{}"))
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == mode


def test_leftover_temporary_files_are_cleaned_on_the_next_write(tmp_path):
    old = tmp_path / ".a.npz.dead.tmp"
    fresh = tmp_path / ".a.npz.live.tmp"
    other = tmp_path / ".b.npz.dead.tmp"
    for path in (old, fresh, other):
        path.write_bytes(b"half")
    past = time.time() - STALE_TMP_SECONDS - 10
    os.utime(old, (past, past))
    os.utime(other, (past, past))
    atomic_write(tmp_path / "a.npz", lambda f: f.write(b"x"))
    assert not old.exists() and fresh.exists() and other.exists()  # another file's leftovers wait for its write


def test_writers_that_open_files_by_name_write_beside_and_leave_nothing_on_error(tmp_path):
    path = tmp_path / "out" / "tracks.mp4"
    old = os.umask(0o077)
    try:
        with atomic_path(path, ".mp4") as tmp:
            assert tmp.name.startswith(".tracks.mp4.") and tmp.name.endswith(".tmp.mp4") and leftovers(path) == [tmp]
            tmp.write_bytes(b"video")
    finally:
        os.umask(old)
    assert path.read_bytes() == b"video" and path.stat().st_mode & 0o777 == 0o600 and leftovers(path) == []
    with pytest.raises(KeyboardInterrupt), atomic_path(path, ".mp4") as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert path.read_bytes() == b"video" and leftovers(path) == []
    killed = tmp_path / "out" / ".tracks.mp4.k1ll3d.tmp.mp4"  # a killed writer's file: found, removed when stale
    killed.touch()
    assert leftovers(path) == [killed]
    past = time.time() - STALE_TMP_SECONDS - 10
    os.utime(killed, (past, past))
    with atomic_path(path, ".mp4") as tmp:
        tmp.write_bytes(b"again")
    assert not killed.exists()


class CountingSIFT(SIFT):
    def __init__(self):
        super().__init__()
        self.frames = 0

    def _detect(self, image):
        self.frames += 1
        return super()._detect(image)


def test_two_extractions_share_the_work(tmp_path):
    root = davis_layout(tmp_path / "davis", videos=("v0", "v1", "v2"))
    dataset = DavisDataset(root)
    main = FeatureCache.for_dataset(tmp_path / "cache", CountingSIFT(), "davis", dataset)
    other = FeatureCache.for_dataset(tmp_path / "cache", CountingSIFT(), "davis", dataset)
    main.directory.mkdir(parents=True)
    held = threading.Event()

    def other_process():  # holds v0's lock while the main extraction starts, as a second process would
        with FileLock(other._lock_path("v0")):
            held.set()
            while not main.path("v2").exists():
                time.sleep(0.01)
            other.extract_video(dataset.load("v0"), source=dataset.fingerprint("v0"))

    thread = threading.Thread(target=other_process)
    thread.start()
    held.wait()
    stats = main.extract(dataset, progress=False)
    thread.join()
    assert main.backend.frames == 10 and other.backend.frames == 5  # each video extracted once
    assert stats.cached == 1 and stats.frames == 10
    assert main.has("v0", dataset.fingerprint("v0"))


def test_files_of_an_older_format_are_extracted_again_with_one_warning(tmp_path):
    root = davis_layout(tmp_path / "davis", videos=("v0", "v1"), frames=2)
    dataset = DavisDataset(root)
    cache = FeatureCache.for_dataset(tmp_path / "cache", SIFT(), "davis", dataset)
    cache.extract(dataset, progress=False)
    for name in ("v0", "v1"):  # as an earlier release wrote them
        with np.load(cache.path(name)) as npz:
            arrays = {k: npz[k] for k in npz.files if k != "source"}
        arrays["version"] = np.array(1)
        np.savez(cache.path(name), **arrays)
    with pytest.warns(UserWarning, match=r"2 cache files were of an older format \(not 2\)") as caught:
        stats = cache.extract(dataset, progress=False)
    assert len(caught) == 1 and stats.outdated == 2 and cache.has("v0", dataset.fingerprint("v0"))
