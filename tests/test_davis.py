"""DAVIS-layout reader on the real samples of ../shared/data and on hand-made folders, and the DAVIS-layout configs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from PIL import Image

import airobject_pyg
from airobject_pyg.data.davis import DavisDataset, masks_from_labels, read_annotation
from airobject_pyg.data.images import natural_key
from airobject_pyg.data.pretrain.sources import UnlabelledVideos
from airobject_pyg.data.video import DatasetError, VideoDataset

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
MULTI = SHARED / "davis2017_multi"
SINGLE = SHARED / "davis2016_train"

needs_multi = pytest.mark.skipif(not MULTI.is_dir(), reason=f"real DAVIS-2017 sample not found at {MULTI}")
needs_single = pytest.mark.skipif(not SINGLE.is_dir(), reason=f"real DAVIS-2016 sample not found at {SINGLE}")


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


@needs_multi
@pytest.mark.parametrize(
    ("video", "ids", "frames"), [("dogs-jump", {1, 2, 3}, 66), ("schoolgirls", set(range(1, 8)), 80)]
)
def test_davis2017_objects_and_stable_ids(video: str, ids: set[int], frames: int) -> None:
    dataset = DavisDataset(MULTI)
    assert isinstance(dataset, VideoDataset)
    assert dataset.names() == ["dogs-jump", "schoolgirls"]
    clip = dataset.load(video)
    assert (len(clip.frames), clip.height, clip.width) == (frames, 240, 432)
    assert set(clip.object_ids) == ids
    assert [f.image_path.stem for f in clip.frames] == [f"{t:05d}" for t in range(frames)]
    for frame in clip.frames:
        assert set(frame.masks) <= ids
        stacked = np.stack(list(frame.masks.values())).astype(int)
        assert stacked.sum(0).max() == 1, "objects of one palette PNG must be disjoint"
        assert all(m.dtype == np.bool_ and m.shape == (240, 432) and m.any() for m in frame.masks.values())
    for obj in ids:
        pairs = [
            iou(a.masks[obj], b.masks[obj])
            for a, b in zip(clip.frames, clip.frames[1:])
            if obj in a.masks and obj in b.masks
        ]
        assert pairs, f"object {obj} is never in two consecutive frames"
        assert np.mean(np.array(pairs) > 0.3) >= 0.9, f"object {obj}: masks jump between frames, ids not stable"


@needs_multi
def test_palette_ids_match_the_colours_opencv_sees() -> None:
    """Reference path: OpenCV expands the palette to BGR; mapping colours back through the palette gives the ids."""
    path = MULTI / "Annotations" / "schoolgirls" / "00040.png"
    bgr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert bgr.ndim == 3, "OpenCV no longer expands palette PNGs; this reference needs another colour source"
    with Image.open(path) as image:
        palette = np.array(image.getpalette()[: 3 * 256]).reshape(-1, 3)
    reference = np.zeros(bgr.shape[:2], dtype=np.uint8)
    unmatched = np.ones(bgr.shape[:2], dtype=bool)
    for index in range(255):  # the first palette index of a colour wins (later entries may repeat colours)
        hit = unmatched & (bgr[..., ::-1] == palette[index]).all(-1)
        reference[hit] = index
        unmatched &= ~hit
        if not unmatched.any():
            break
    assert not unmatched.any()
    np.testing.assert_array_equal(read_annotation(path), reference)
    assert set(np.unique(reference)) == set(range(8))


@needs_single
def test_davis2016_one_object_per_video_sampled() -> None:
    dataset = DavisDataset(SINGLE)
    assert len(dataset) == 30
    for name in dataset.names():
        pngs = sorted((SINGLE / "Annotations" / name).glob("*.png"))
        seen: set[int] = set()
        for path in (pngs[0], pngs[len(pngs) // 2], pngs[-1]):
            labels = read_annotation(path)
            assert labels.shape == (480, 854)
            seen |= set(np.unique(labels).tolist())
        assert seen == {0, 1}, f"{name}: expected background and object 1 in its first, middle and last masks"
    clip = dataset.load("bear")
    assert clip.object_ids == [1] and (clip.height, clip.width) == (480, 854)
    assert [f.image_path.stem for f in clip.frames[:3]] == ["00000", "00003", "00006"]


@needs_single
@pytest.mark.slow
def test_davis2016_full_scan() -> None:
    dataset = DavisDataset(SINGLE)
    total = 0
    for name in dataset.names():
        clip = dataset.load(name)
        assert clip.object_ids == [1], name
        total += len(clip.frames)
    assert total == len(list((SINGLE / "JPEGImages").glob("*/*.jpg")))


def save_palette(path: Path, labels: np.ndarray) -> None:
    image = Image.fromarray(labels.astype(np.uint8), mode="P")
    palette = np.random.default_rng(0).integers(0, 256, (256, 3)).astype(np.uint8)
    image.putpalette(palette.flatten().tolist())
    path.parent.mkdir(parents=True, exist_ok=True)
    image.save(path)


def save_jpeg(path: Path, height: int, width: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((height, width, 3), 128, np.uint8))


def make_davis(root: Path, video: str = "clip", stems=("00000", "00001", "00002"), size=(6, 8)) -> np.ndarray:
    labels = np.zeros(size, dtype=np.uint8)
    labels[0:2, 0:3] = 1
    labels[3:5, 4:8] = 2
    labels[5, :] = 255
    for stem in stems:
        save_jpeg(root / "JPEGImages" / video / f"{stem}.jpg", *size)
        save_palette(root / "Annotations" / video / f"{stem}.png", labels)
    return labels


def test_palette_void_is_no_object(tmp_path: Path) -> None:
    labels = make_davis(tmp_path)
    clip = DavisDataset(tmp_path).load("clip")
    masks = clip.frames[0].masks
    assert sorted(masks) == [1, 2]
    np.testing.assert_array_equal(masks[1], labels == 1)
    np.testing.assert_array_equal(masks[2], labels == 2)
    assert not any(m[5].any() for m in masks.values()), "void row must belong to no object"


@pytest.mark.parametrize(
    ("array", "mode"),
    [(np.array([[0, 255], [255, 0]], np.uint8), "L"), (np.array([[0, 1], [1, 0]], np.uint8), "L"), (None, "1")],
)
def test_grey_png_is_binary_object_one(tmp_path: Path, array, mode: str) -> None:
    path = tmp_path / "m.png"
    if mode == "1":
        Image.fromarray(np.array([[False, True], [True, False]])).save(path)
    else:
        Image.fromarray(array, mode=mode).save(path)
    with Image.open(path) as image:
        assert image.mode == mode
    labels = read_annotation(path)
    np.testing.assert_array_equal(labels, [[0, 1], [1, 0]])
    assert masks_from_labels(labels).keys() == {1}


def test_colour_png_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "rgb.png"
    Image.new("RGB", (4, 4)).save(path)
    with pytest.raises(DatasetError, match=r"rgb\.png: image mode 'RGB' is neither a palette PNG"):
        read_annotation(path)


def test_frame_without_annotation_has_no_masks_and_numeric_order(tmp_path: Path) -> None:
    make_davis(tmp_path, stems=("1", "2", "10"))
    save_jpeg(tmp_path / "JPEGImages" / "clip" / "11.jpg", 6, 8)
    clip = DavisDataset(tmp_path).load("clip")
    assert [f.image_path.stem for f in clip.frames] == ["1", "2", "10", "11"]
    assert [sorted(f.masks) for f in clip.frames] == [[1, 2], [1, 2], [1, 2], []]


def test_natural_key_orders_numbers_as_numbers() -> None:
    names = ["img10", "img2", "img1", "img01", "frame_9_b", "frame_10_a", "10", "9", "b", "a2", "a10"]
    expected = ["9", "10", "a2", "a10", "b", "frame_9_b", "frame_10_a", "img01", "img1", "img2", "img10"]
    assert sorted(names, key=natural_key) == expected


def test_frames_named_with_a_prefix_play_in_natural_order(tmp_path: Path) -> None:
    stems = [f"img{t}" for t in range(1, 13)]
    make_davis(tmp_path, stems=stems[::-1])
    assert [f.image_path.stem for f in DavisDataset(tmp_path).load("clip").frames] == stems
    frames = UnlabelledVideos(tmp_path / "JPEGImages").load("clip").frames  # the pre-training sources: the same
    assert [f.image_path.stem for f in frames] == stems


def test_mask_of_wrong_size_names_both_files(tmp_path: Path) -> None:
    make_davis(tmp_path)
    save_palette(tmp_path / "Annotations" / "clip" / "00001.png", np.ones((5, 8), np.uint8))
    with pytest.raises(
        DatasetError,
        match=r"mask .*Annotations/clip/00001\.png is 5x8 \(HxW\) but its frame .*JPEGImages/clip/00001\.jpg is 6x8",
    ):
        DavisDataset(tmp_path).load("clip")


def test_annotation_without_image_names_the_missing_file(tmp_path: Path) -> None:
    make_davis(tmp_path)
    (tmp_path / "JPEGImages" / "clip" / "00002.jpg").unlink()
    with pytest.raises(
        DatasetError, match=r"annotation .*00002\.png has no image \(.*JPEGImages/clip/00002\.jpg does not"
    ):
        DavisDataset(tmp_path).load("clip")


def test_frames_of_different_sizes(tmp_path: Path) -> None:
    make_davis(tmp_path)
    save_jpeg(tmp_path / "JPEGImages" / "clip" / "00002.jpg", 7, 8)
    with pytest.raises(DatasetError, match=r"00002\.jpg is 7x8 \(HxW\) but .*00000\.jpg is 6x8"):
        DavisDataset(tmp_path).load("clip")


def test_unknown_video_lists_what_exists(tmp_path: Path) -> None:
    make_davis(tmp_path, video="alpha")
    make_davis(tmp_path, video="beta")
    with pytest.raises(DatasetError, match=r"'gamma' .*holds 2 videos, e\.g\. 'alpha', 'beta'"):
        DavisDataset(tmp_path, videos=["gamma"])
    with pytest.raises(DatasetError, match=r"no selected video named 'gamma' \(selected: alpha, beta\)"):
        DavisDataset(tmp_path).load("gamma")
    split = tmp_path / "val.txt"
    split.write_text("beta\n")
    assert DavisDataset(tmp_path, videos=split).names() == ["beta"]


def test_missing_folders(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"folder .*JPEGImages does not exist"):
        DavisDataset(tmp_path)
    make_davis(tmp_path)
    save_jpeg(tmp_path / "JPEGImages" / "unlabelled" / "00000.jpg", 6, 8)
    with pytest.raises(DatasetError, match=r"annotation folder .*Annotations/unlabelled does not exist"):
        DavisDataset(tmp_path).load("unlabelled")
    (tmp_path / "JPEGImages" / "empty").mkdir()
    with pytest.raises(DatasetError, match=r"JPEGImages/empty holds no \.jpg image"):
        DavisDataset(tmp_path).load("empty")


def compose_data(tmp_path: Path, overrides: list[str]):
    conf = Path(airobject_pyg.__file__).parent / "conf"
    primary = tmp_path / "probe_config"
    primary.mkdir(exist_ok=True)
    (primary / "probe.yaml").write_text(
        "defaults:\n  - data: davis\n  - _self_\n"
        f"paths:\n  shared_data: {SHARED}\n"
        f"hydra:\n  searchpath:\n    - file://{conf}\n"
    )
    with initialize_config_dir(str(primary), version_base="1.3"):
        return compose("probe", overrides=overrides)


@needs_multi
def test_davis_config_loads_shared_data(tmp_path: Path) -> None:
    cfg = compose_data(tmp_path, [])
    assert cfg.data.name == "davis" and set(cfg.data.splits) == {"test"}
    test = instantiate(cfg.data.splits.test)
    assert test.root == MULTI
    assert test.load("dogs-jump").object_ids == [1, 2, 3]


@needs_single
def test_davis2016_config_loads_shared_data(tmp_path: Path) -> None:
    cfg = compose_data(tmp_path, ["data=davis2016", "data.splits.test.videos=[bear]"])
    assert cfg.data.name == "davis2016"
    test = instantiate(cfg.data.splits.test)
    assert test.root == SINGLE and test.names() == ["bear"]
    assert test.load("bear").object_ids == [1]


def test_tao_vos_config_joins_train_and_val(tmp_path: Path) -> None:
    root = tmp_path / "tao_vos"
    make_davis(root / "train", video="ArgoVerse_a")
    make_davis(root / "val", video="LaSOT_b")
    cfg = compose_data(tmp_path, ["data=tao_vos", f"data.root={root}"])
    assert cfg.data.name == "tao_vos" and set(cfg.data.splits) == {"test"}
    test = instantiate(cfg.data.splits.test)
    assert isinstance(test, VideoDataset)
    assert test.names() == ["ArgoVerse_a", "LaSOT_b"]
    assert test.load("LaSOT_b").object_ids == [1, 2]
