"""The extraction cache: exact round trip, resume after an interruption, atomic writes, corrupt files, the command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from airobject_pyg.data.video import DatasetError, Frame, Video
from airobject_pyg.features import SIFT, CacheError, FeatureCache, KeypointBackend, extract_frame, settings_key
from airobject_pyg.io import atomic_write
from airobject_pyg.pipeline import extract_splits

CONF = Path(__file__).resolve().parents[1] / "src" / "airobject_pyg" / "conf"
HEIGHT, WIDTH = 48, 64


class TinyDataset:
    """A `VideoDataset` of small textured videos written to ``root`` with OpenCV.

    Per frame ``t``: object 1 is a rectangle in every frame; object 2 a rectangle absent from frame 1; object 3 a
    single pixel that grid keypoints never hit (0 points); object 4 an all-False mask (left out of the features).
    """

    def __init__(self, root: str | Path, videos=("a", "b"), num_frames: int = 4, bad_mask_in: str | None = None):
        self.root = Path(root)
        self.videos = list(videos)
        self.num_frames = num_frames
        self.bad_mask_in = bad_mask_in
        for v, name in enumerate(self.videos):
            (self.root / name).mkdir(parents=True, exist_ok=True)
            for t in range(num_frames):
                path = self.root / name / f"{t:05d}.png"
                if not path.exists():
                    rng = np.random.default_rng(100 * v + t)
                    small = rng.integers(0, 256, (HEIGHT // 4, WIDTH // 4), dtype=np.uint8)
                    cv2.imwrite(str(path), cv2.resize(small, (WIDTH, HEIGHT), interpolation=cv2.INTER_CUBIC))

    def names(self) -> list[str]:
        return list(self.videos)

    def __len__(self) -> int:
        return len(self.videos)

    def load(self, name: str) -> Video:
        frames = []
        for t in range(self.num_frames):
            masks = {1: np.zeros((HEIGHT, WIDTH), bool), 3: np.zeros((HEIGHT, WIDTH), bool)}
            masks[1][4 : 30 + t, 3:40] = True
            masks[3][2, 2] = True
            masks[4] = np.zeros((HEIGHT, WIDTH), bool)
            if t != 1:
                masks[2] = np.zeros((HEIGHT, WIDTH), bool)
                masks[2][20:46, 38:60] = True
            if name == self.bad_mask_in and t == 2:
                masks[2] = np.zeros((HEIGHT + 1, WIDTH), bool)
            frames.append(Frame(self.root / name / f"{t:05d}.png", masks))
        return Video(name, frames, HEIGHT, WIDTH)


class GridBackend(KeypointBackend):
    """Keypoints on a grid (at +0.4 px, and one just past the right edge); descriptors from the pixel values.

    Counts its calls and raises after ``fail_after`` of them, like an extraction killed mid-run.
    """

    name = "grid"
    dim = 3

    def __init__(self, step: int = 5, fail_after: int | None = None, on_call=None):
        super().__init__(None)
        self.step = step
        self.fail_after = fail_after
        self.on_call = on_call
        self.calls = 0

    def settings(self) -> dict:
        return {"step": self.step}

    def _detect(self, grey):
        if self.fail_after is not None and self.calls >= self.fail_after:
            raise KeyboardInterrupt("simulated interruption")
        if self.on_call is not None:
            self.on_call(self.calls)
        self.calls += 1
        ys, xs = np.mgrid[0 : grey.shape[0] : self.step, 0 : grey.shape[1] : self.step]
        keypoints = np.stack([xs.ravel() + 0.4, ys.ravel() + 0.4], axis=1)
        keypoints = np.vstack([keypoints, [[grey.shape[1] - 0.5, 10.0]]]).astype(np.float32)
        cols, rows = np.clip(np.floor(keypoints + 0.5).astype(int), 0, [grey.shape[1] - 1, grey.shape[0] - 1]).T
        descriptors = np.stack([grey[rows, cols], keypoints[:, 0], keypoints[:, 1]], axis=1).astype(np.float32)
        return keypoints, descriptors


def reference_points(keypoints, descriptors, mask):
    """Slow reference: a loop over keypoints with the nearest-pixel rule."""
    keep = []
    for i, (x, y) in enumerate(keypoints):
        col, row = int(np.floor(x + 0.5)), int(np.floor(y + 0.5))
        if 0 <= row < mask.shape[0] and 0 <= col < mask.shape[1] and mask[row, col]:
            keep.append(i)
    rows, cols = np.nonzero(mask)
    return keypoints[keep], descriptors[keep], (cols.min(), rows.min(), cols.max(), rows.max())


def stray_files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.rglob("*") if p.name.endswith(".tmp"))


@pytest.fixture
def dataset(tmp_path) -> TinyDataset:
    return TinyDataset(tmp_path / "videos")


def test_round_trip_is_exact_and_matches_a_slow_reference(dataset, tmp_path):
    backend = GridBackend()
    cache = FeatureCache(tmp_path / "cache", backend, "tiny")
    stats = cache.extract(dataset, progress=False)
    assert stats.videos == 2 and stats.cached == 0 and stats.frames == 8
    # Objects 1 and 3 in every frame, 2 in 3 of 4 frames; object 4's mask is empty.
    assert stats.object_frames == 2 * (4 + 4 + 3) and stats.empty_object_frames == 2 * 4
    for name in dataset.names():
        video = dataset.load(name)
        loaded = cache.load(name)
        assert loaded.name == name and loaded.image_size == (HEIGHT, WIDTH) and len(loaded.frames) == 4
        assert loaded.image_paths == tuple(str(f.image_path) for f in video.frames)
        for frame, objects in zip(video.frames, loaded.frames):
            keypoints, descriptors = GridBackend()(cv2.imread(str(frame.image_path), cv2.IMREAD_GRAYSCALE))
            assert sorted(objects) == sorted(k for k, m in frame.masks.items() if m.any())
            for obj, points in objects.items():
                kp, desc, box = reference_points(keypoints, descriptors, frame.masks[obj])
                assert points.keypoints.dtype == np.float32 and points.descriptors.dtype == np.float32
                assert np.array_equal(points.keypoints, kp) and np.array_equal(points.descriptors, desc)
                assert points.box == box
            assert len(objects[3]) == 0 and objects[3].descriptors.shape == (0, 3)
    total = sum(len(p) for f in cache.load("a").frames + cache.load("b").frames for p in f.values())
    assert stats.keypoints == total


def test_sift_features_round_trip(dataset, tmp_path):
    backend = SIFT(max_keypoints=50)
    cache = FeatureCache(tmp_path / "cache", backend, "tiny")
    cache.extract(dataset, progress=False)
    frame = dataset.load("b").frames[2]
    expected = extract_frame(backend, frame, (HEIGHT, WIDTH))
    loaded = cache.load("b").frames[2]
    assert sorted(loaded) == sorted(expected)
    for obj in expected:
        assert np.array_equal(loaded[obj].keypoints, expected[obj].keypoints)
        assert np.array_equal(loaded[obj].descriptors, expected[obj].descriptors)
        assert loaded[obj].descriptors.shape[1] == 128


def test_rerun_skips_cached_videos(dataset, tmp_path):
    FeatureCache(tmp_path / "cache", GridBackend(), "tiny").extract(dataset, progress=False)
    again = GridBackend()
    stats = FeatureCache(tmp_path / "cache", again, "tiny").extract(dataset, progress=False)
    assert again.calls == 0 and stats.cached == 2 and stats.frames == 0


def test_interrupted_run_resumes_computing_only_the_missing_frames(dataset, tmp_path):
    cache_dir = tmp_path / "cache"
    failing = GridBackend(fail_after=6)
    with pytest.raises(KeyboardInterrupt):
        FeatureCache(cache_dir, failing, "tiny").extract(dataset, progress=False)
    cache = FeatureCache(cache_dir, GridBackend(), "tiny")
    assert failing.calls == 6 and cache.has("a") and not cache.has("b")
    assert cache.directory.joinpath("b.partial.npz").is_file()
    assert stray_files(cache_dir) == []

    resumed = GridBackend()
    stats = FeatureCache(cache_dir, resumed, "tiny").extract(dataset, progress=False)
    assert resumed.calls == 2 and stats.frames == 2 and stats.cached == 1
    assert not cache.directory.joinpath("b.partial.npz").exists()

    FeatureCache(tmp_path / "clean", GridBackend(), "tiny").extract(dataset, progress=False)
    clean = FeatureCache(tmp_path / "clean", GridBackend(), "tiny").load("b")
    for got, want in zip(cache.load("b").frames, clean.frames):
        assert sorted(got) == sorted(want)
        for obj in want:
            assert np.array_equal(got[obj].keypoints, want[obj].keypoints)
            assert np.array_equal(got[obj].descriptors, want[obj].descriptors)
            assert got[obj].box == want[obj].box


def test_periodic_checkpoints_survive_a_hard_kill(dataset, tmp_path):
    cache = FeatureCache(tmp_path / "cache", GridBackend(), "tiny", checkpoint_seconds=0)
    partial = cache.directory / "a.partial.npz"
    seen = []

    def check(call):
        # Before computing frame `call` of video a, the frames before it are already on disk.
        if 0 < call < 4:
            seen.append(len(np.load(partial)["image_paths"]))

    cache.backend = GridBackend(on_call=check)
    cache.extract(TinyDataset(dataset.root, videos=("a",)), progress=False)
    assert seen == [1, 2, 3] and not partial.exists()


def test_corrupt_or_truncated_files_are_recomputed_with_a_warning(dataset, tmp_path):
    FeatureCache(tmp_path / "cache", GridBackend(), "tiny").extract(dataset, progress=False)
    cache = FeatureCache(tmp_path / "cache", GridBackend(), "tiny")
    good = cache.load("a")
    cache.path("a").write_bytes(b"not an npz at all")
    data = cache.path("b").read_bytes()
    cache.path("b").write_bytes(data[: len(data) // 2])
    assert not cache.has("a") and not cache.has("b")
    with pytest.raises(CacheError, match=r"a\.npz is unreadable"):
        cache.load("a")
    with pytest.warns(UserWarning, match="unreadable: extracting the video again"):
        stats = cache.extract(dataset, progress=False)
    assert cache.backend.calls == 8 and stats.frames == 8
    assert np.array_equal(cache.load("a").frames[0][1].keypoints, good.frames[0][1].keypoints)


def test_inconsistent_file_is_a_cache_error(dataset, tmp_path):
    cache = FeatureCache(tmp_path / "cache", GridBackend(), "tiny")
    cache.extract(TinyDataset(dataset.root, videos=("a",)), progress=False)
    with np.load(cache.path("a")) as npz:
        arrays = dict(npz)
    arrays["offset"] = arrays["offset"][:-1]
    np.savez(cache.path("a"), **arrays)
    with pytest.raises(CacheError, match="inconsistent"):
        cache.load("a")
    other = FeatureCache(tmp_path / "cache", SIFT(), "tiny")
    with pytest.raises(FileNotFoundError, match="run the extraction first"):
        other.load("a")


def test_partial_file_of_another_video_is_ignored(dataset, tmp_path):
    cache_dir = tmp_path / "cache"
    with pytest.raises(KeyboardInterrupt):
        FeatureCache(cache_dir, GridBackend(fail_after=2), "tiny").extract(dataset, progress=False)
    changed = TinyDataset(tmp_path / "other", videos=("a",))
    backend = GridBackend()
    with pytest.warns(UserWarning, match="its frames are not those of the video"):
        FeatureCache(cache_dir, backend, "tiny").extract(changed, progress=False)
    assert backend.calls == 4


def test_atomic_write_leaves_the_old_file_on_error(tmp_path):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")

    def fail(f):
        f.write(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(target, fail)
    assert target.read_bytes() == b"old" and os.listdir(tmp_path) == ["out.bin"]
    atomic_write(target, lambda f: f.write(b"new"))
    assert target.read_bytes() == b"new" and os.listdir(tmp_path) == ["out.bin"]


def test_interruption_while_writing_leaves_no_partial_npz(dataset, tmp_path, monkeypatch):
    cache = FeatureCache(tmp_path / "cache", GridBackend(), "tiny")

    def interrupted_savez(file, **arrays):
        file.write(b"PK\x03\x04 truncated")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", interrupted_savez)
    with pytest.raises(KeyboardInterrupt):
        cache.extract(dataset, progress=False)
    monkeypatch.undo()
    assert not cache.path("a").exists() and stray_files(tmp_path / "cache") == []
    assert not cache.has("a")


def test_settings_pick_the_directory(tmp_path):
    a = FeatureCache(tmp_path, SIFT(max_keypoints=100), "tiny")
    b = FeatureCache(tmp_path, SIFT(max_keypoints=200), "tiny")
    assert a.directory != b.directory and a.directory.parent.name == settings_key(SIFT(max_keypoints=100))
    assert a.directory == FeatureCache(tmp_path, SIFT(max_keypoints=100), "tiny").directory
    assert a.directory.parent.name.startswith("sift-")


def test_dataset_directory_is_keyed_by_name_and_root(tmp_path):
    one = TinyDataset(tmp_path / "one", videos=("a",), num_frames=1)
    two = TinyDataset(tmp_path / "two", videos=("a",), num_frames=1)
    a = FeatureCache.for_dataset(tmp_path / "cache", SIFT(), "tiny", one)
    assert a.directory.parent == tmp_path / "cache" / settings_key(SIFT())
    assert a.directory.name.startswith("tiny-") and len(a.directory.name) == len("tiny-") + 8
    assert a.directory == FeatureCache.for_dataset(tmp_path / "cache", SIFT(), "tiny", one).directory
    assert a.directory != FeatureCache.for_dataset(tmp_path / "cache", SIFT(), "tiny", two).directory


def test_the_datamodule_reads_the_directory_the_extract_command_writes(tmp_path):
    from airobject_pyg.graphs import ObjectGraphBuilder
    from airobject_pyg.lightning.datamodule import VideoObjectDataModule

    dataset = TinyDataset(tmp_path / "one", videos=("a",), num_frames=1)
    cache = FeatureCache.for_dataset(tmp_path, SIFT(), "tiny", dataset)
    dm = VideoObjectDataModule("tiny", {"test": lambda: dataset}, SIFT(), tmp_path, ObjectGraphBuilder())
    assert dm.cache("test").directory == cache.directory


def test_settings_json_records_the_backend(dataset, tmp_path):
    cache = FeatureCache(tmp_path / "cache", GridBackend(step=7), "tiny")
    cache.extract(TinyDataset(dataset.root, videos=("a",), num_frames=1), progress=False)
    record = json.loads((cache.backend_dir / "settings.json").read_text())
    assert record == {"backend": "grid", "dim": 3, "settings": {"step": 7}}


def test_bad_inputs_name_the_file(dataset, tmp_path):
    bad = TinyDataset(dataset.root, bad_mask_in="b")
    cache = FeatureCache(tmp_path / "cache", GridBackend(), "tiny")
    with pytest.raises(DatasetError, match=r"mask of object 2 for frame .*b/00002\.png has shape \[49, 64\]"):
        cache.extract(bad, progress=False)
    (dataset.root / "a" / "00001.png").write_bytes(b"garbage")
    with pytest.raises(DatasetError, match=r"cannot read image .*a/00001\.png: OpenCV cannot decode it"):
        FeatureCache(tmp_path / "c2", GridBackend(), "tiny").extract(dataset, progress=False)
    frame = Frame(tmp_path / "missing.jpg", {})
    with pytest.raises(DatasetError, match="missing.jpg: it does not exist"):
        extract_frame(GridBackend(), frame, (HEIGHT, WIDTH))
    small = Frame(dataset.root / "b" / "00000.png", {})
    with pytest.raises(DatasetError, match=r"00000\.png is 48x64 \(HxW\) but its video is 50x64"):
        extract_frame(GridBackend(), small, (50, 64))


@pytest.mark.parametrize("name", ["", "..", "x/y"])
def test_video_names_must_be_file_names(tmp_path, name):
    with pytest.raises(ValueError, match="video name must be a plain file name"):
        FeatureCache(tmp_path, GridBackend(), "tiny").path(name)


def test_dataset_name_must_be_relative(tmp_path):
    with pytest.raises(ValueError, match="dataset_name must be a relative name"):
        FeatureCache(tmp_path, GridBackend(), "../up")


def tiny_data_config(directory: Path, root: Path) -> Path:
    """A data config group option ``tiny`` (train and val splits of TinyDataset) in an extra search path."""
    (directory / "data").mkdir(parents=True)
    (directory / "data" / "tiny.yaml").write_text(
        "name: tiny\n"
        f"root: {root}\n"
        "splits:\n"
        "  train: {_target_: test_cache.TinyDataset, root: '${data.root}', videos: [a, b], num_frames: 2}\n"
        "  val: {_target_: test_cache.TinyDataset, root: '${data.root}', videos: [c], num_frames: 2}\n"
    )
    return directory


def test_extract_splits_from_the_composed_config(tmp_path):
    extra = tiny_data_config(tmp_path / "extra_conf", tmp_path / "videos")
    overrides = [f"hydra.searchpath=[file://{extra}]", "data=tiny", f"paths.cache_dir={tmp_path / 'cache'}"]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="extract", overrides=[*overrides, "features.backend.max_keypoints=64"])
        wrong = compose(config_name="extract", overrides=[*overrides, "features.dim=256"])
    results = extract_splits(cfg, progress=False)
    assert sorted(results) == ["train", "val"]  # the test split is not in the data config
    assert results["train"].frames == 4 and results["val"].frames == 2
    cache = FeatureCache.for_dataset(
        tmp_path / "cache", SIFT(max_keypoints=64), "tiny", TinyDataset(tmp_path / "videos")
    )
    assert cache.has("a") and cache.has("c") and cache.load("c").frames[0][1].descriptors.shape[1] == 128
    with pytest.raises(ValueError, match="features.dim is 256 but SIFT gives 128-D"):
        extract_splits(wrong, progress=False)


def test_extract_command_runs_end_to_end(tmp_path):
    extra = tiny_data_config(tmp_path / "extra_conf", tmp_path / "videos")
    command = [
        sys.executable,
        "-m",
        "airobject_pyg.extract",
        f"hydra.searchpath=[file://{extra}]",
        "data=tiny",
        "features=sift",
        f"paths.cache_dir={tmp_path / 'cache'}",
        f"hydra.run.dir={tmp_path / 'run'}",
        "splits=[train]",
        "progress=false",
    ]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    cache = FeatureCache.for_dataset(
        tmp_path / "cache", SIFT(max_keypoints=2048), "tiny", TinyDataset(tmp_path / "videos")
    )
    assert cache.has("a") and cache.has("b") and not cache.has("c")  # splits=[train]: val's video c is not extracted
    assert "frames=4" in done.stdout + done.stderr
    with zipfile.ZipFile(cache.path("a")) as archive:
        assert archive.testzip() is None
