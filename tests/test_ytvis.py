"""YouTube-VIS reader, split files and the YouTube-VIS style data configs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from PIL import Image
from pycocotools import mask as mask_util

import airobject_pyg
from airobject_pyg.data.splits import VideoUnion, read_video_list, select
from airobject_pyg.data.video import DatasetError, VideoDataset
from airobject_pyg.data.ytvis import YTVISDataset, compressed_runs, decode_segmentation

H, W = 8, 10


def runs_of(mask: np.ndarray) -> list[int]:
    """Uncompressed COCO RLE counts of a mask, by a plain loop: column-major, starting with a background run."""
    runs, current, length = [], 0, 0
    for value in mask.flatten(order="F"):
        if int(value) != current:
            runs.append(length)
            current, length = int(value), 0
        length += 1
    runs.append(length)
    return runs


def rle_list(mask: np.ndarray) -> dict:
    return {"size": list(mask.shape), "counts": runs_of(mask)}


def rle_string(mask: np.ndarray) -> dict:
    encoded = mask_util.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": list(mask.shape), "counts": encoded["counts"].decode("ascii")}


def box(rows: slice, cols: slice, shape: tuple[int, int] = (H, W)) -> np.ndarray:
    mask = np.zeros(shape, dtype=bool)
    mask[rows, cols] = True
    return mask


def write_json(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data))
    return path


def write_frames(image_root: Path, file_names: list[str], height: int = H, width: int = W) -> None:
    for name in file_names:
        (image_root / name).parent.mkdir(parents=True, exist_ok=True)
        Image.new("RGB", (width, height), (90, 120, 30)).save(image_root / name)


def video_record(vid: int, folder: str, frames: int, height: int = H, width: int = W) -> dict:
    names = [f"{folder}/{t:05d}.jpg" for t in range(frames)]
    return {"id": vid, "file_names": names, "height": height, "width": width, "length": frames}


# Known masks of video "0043f083b5" (4 frames): object 7 in every encoding, object 9 absent from frames 0 and 2.
RECT = box(slice(2, 6), slice(3, 9))
TWO_BOXES = box(slice(0, 2), slice(0, 2)) | box(slice(5, 7), slice(5, 8))
CORNER = box(slice(0, 1), slice(0, 1))
FULL = np.ones((H, W), dtype=bool)


def known_dataset() -> dict:
    return {
        "videos": [video_record(1, "0043f083b5", 4), video_record(2, "ffd7c15f47", 2)],
        "annotations": [
            {
                "id": 7,
                "video_id": 1,
                "category_id": 3,
                "iscrowd": 0,
                # Polygon corners lie on pixel edges: x 3..9, y 2..6 covers rows 2-5 and columns 3-8 (== RECT).
                "segmentations": [
                    rle_string(RECT),
                    rle_list(TWO_BOXES),
                    None,
                    [[3, 2, 9, 2, 9, 6, 3, 6]],
                ],
                "areas": [24, 10, None, 24],
                "bboxes": [None] * 4,
            },
            {
                "id": 9,
                "video_id": 1,
                "category_id": 1,
                "iscrowd": 0,
                "segmentations": [None, rle_string(CORNER), None, [[0, 0, 2, 0, 2, 2, 0, 2], [5, 5, 8, 5, 8, 7, 5, 7]]],
            },
            {"id": 11, "video_id": 2, "category_id": 1, "segmentations": [rle_list(FULL), rle_string(FULL)]},
        ],
        "categories": [{"id": 1, "name": "person"}, {"id": 3, "name": "car"}],
    }


@pytest.fixture
def known(tmp_path: Path) -> YTVISDataset:
    data = known_dataset()
    write_frames(tmp_path / "JPEGImages", [n for v in data["videos"] for n in v["file_names"]])
    return YTVISDataset(write_json(tmp_path / "train.json", data), tmp_path / "JPEGImages")


def test_known_masks_come_back_exactly(known: YTVISDataset, tmp_path: Path) -> None:
    assert isinstance(known, VideoDataset)
    assert known.names() == ["0043f083b5", "ffd7c15f47"] and len(known) == 2
    assert known.root == tmp_path / "JPEGImages"
    video = known.load("0043f083b5")
    assert (video.name, video.height, video.width, len(video.frames)) == ("0043f083b5", H, W, 4)
    assert [f.image_path for f in video.frames] == [
        tmp_path / "JPEGImages" / f"0043f083b5/{t:05d}.jpg" for t in range(4)
    ]
    assert [sorted(f.masks) for f in video.frames] == [[7], [7, 9], [], [7, 9]]
    expected = {(0, 7): RECT, (1, 7): TWO_BOXES, (1, 9): CORNER, (3, 7): RECT, (3, 9): TWO_BOXES}
    for (t, obj), mask in expected.items():
        got = video.frames[t].masks[obj]
        assert got.dtype == np.bool_ and got.shape == (H, W)
        np.testing.assert_array_equal(got, mask, err_msg=f"frame {t}, object {obj}")
    assert video.object_ids == [7, 9]
    other = known.load("ffd7c15f47")
    assert all(np.array_equal(f.masks[11], FULL) for f in other.frames)


def test_selection_by_list_and_split_file(tmp_path: Path) -> None:
    annotation = write_json(tmp_path / "a.json", known_dataset())
    assert YTVISDataset(annotation, tmp_path, videos=["ffd7c15f47"], check_images=False).names() == ["ffd7c15f47"]
    split = tmp_path / "test.txt"
    split.write_text("# the authors' format\nffd7c15f47\n\n0043f083b5   # trailing comment\n")
    dataset = YTVISDataset(annotation, tmp_path, videos=str(split), check_images=False)
    assert dataset.names() == ["ffd7c15f47", "0043f083b5"]
    with pytest.raises(DatasetError, match="exists but is not among the selected"):
        YTVISDataset(annotation, tmp_path, videos=["ffd7c15f47"], check_images=False).load("0043f083b5")


def test_names_fall_back_to_ids(tmp_path: Path) -> None:
    data = known_dataset()
    data["videos"][1]["file_names"] = [f"0043f083b5/{t:05d}.jpg" for t in range(2)]
    dataset = YTVISDataset(write_json(tmp_path / "a.json", data), tmp_path, check_images=False)
    assert dataset.names() == ["1", "2"] and dataset.video_id("2") == 2
    data["videos"][1]["file_names"] = ["00000.jpg", "00001.jpg"]
    assert YTVISDataset(write_json(tmp_path / "b.json", data), tmp_path, check_images=False).names() == ["1", "2"]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["videos"][0].pop("file_names"), r"a\.json: video id 1 has no 'file_names' key"),
        (lambda d: d["videos"][0].pop("id"), r"video #0 has no 'id' key"),
        (lambda d: d["annotations"][1].pop("segmentations"), r"annotation id 9 has no 'segmentations' key"),
        (lambda d: d["annotations"][2].pop("video_id"), r"annotation id 11 has no 'video_id' key"),
        (lambda d: d.pop("annotations"), r"a\.json: has no 'annotations' key"),
        (lambda d: d["annotations"][0]["segmentations"].pop(), r"annotation id 7: 'segmentations' has 3 entries but "),
        (lambda d: d["annotations"][1].update(video_id=5), r"annotation id 9 refers to video id 5"),
        (lambda d: d["annotations"][1].update(id=7), r"annotation id 7 appears twice"),
        (lambda d: d["videos"][1].update(id=1), r"video id 1 appears twice"),
        (lambda d: d["videos"][0].update(length=5), r"'length' is 5 but 'file_names' lists 4 frames"),
        (lambda d: d["videos"][0].update(height=0), r"height and width must be positive integers"),
    ],
)
def test_structure_errors_name_file_and_id(tmp_path: Path, edit, message: str) -> None:
    data = known_dataset()
    edit(data)
    with pytest.raises(DatasetError, match=message):
        YTVISDataset(write_json(tmp_path / "a.json", data), tmp_path, check_images=False)


def test_malformed_json_gives_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{"videos": [\n  {"id": 1,,}\n]}')
    with pytest.raises(DatasetError, match=r"broken\.json: malformed JSON at line 2, column 12"):
        YTVISDataset(path, tmp_path)
    with pytest.raises(DatasetError, match=r"missing\.json: no such file"):
        YTVISDataset(tmp_path / "missing.json", tmp_path)


@pytest.mark.parametrize(
    ("segmentation", "message"),
    [
        ({"size": [4, 4], "counts": [16]}, r"RLE size \[4, 4\] differs from the video's \[height, width\] = \[8, 10\]"),
        ({"size": [H, W], "counts": [3, 4]}, r"RLE run lengths sum to 7, expected height x width = 8 x 10 = 80"),
        ({"size": [H, W], "counts": [81, -1]}, r"RLE has a negative run length"),
        ({"size": [H, W], "counts": "zz"}, r"malformed compressed RLE counts: .*not a COCO RLE character"),
        ({"size": [H, W], "counts": "P"}, r"malformed compressed RLE counts: the string ends inside a run length"),
        ({"size": [H, W], "counts": 3}, r"RLE counts must be a string or a list of integers"),
        ({"counts": [80]}, r"RLE has no 'size' key"),
        ([[0, 0, 4, 0]], r"polygon 0 has 4 coordinates, expected an even number of at least 6"),
        ([[0, 0, 4, 0, "a", 1]], r"polygon 0 must be a flat list of numbers"),
        ("rle", r"expected an RLE dict, a polygon list or null, got str"),
        ([[0, 0, 4, 0, 4, 1e9]], r"polygon 0 reaches x in \[0, 4\], y in \[0, 1000000000.0\], far outside the 10x8"),
    ],
)
def test_bad_segmentation_errors_at_load(tmp_path: Path, segmentation, message: str) -> None:
    data = known_dataset()
    data["annotations"][1]["segmentations"][2] = segmentation
    dataset = YTVISDataset(write_json(tmp_path / "a.json", data), tmp_path, check_images=False)
    dataset.load("ffd7c15f47")
    with pytest.raises(DatasetError, match=r"a\.json: annotation id 9, frame 2 of video '0043f083b5': " + message):
        dataset.load("0043f083b5")


def test_unknown_video_in_selection_names_it_and_the_file(tmp_path: Path) -> None:
    annotation = write_json(tmp_path / "a.json", known_dataset())
    with pytest.raises(DatasetError, match=r"a\.json does not hold: 'nosuchvideo'"):
        YTVISDataset(annotation, tmp_path, videos=["nosuchvideo"])
    split = tmp_path / "split.txt"
    split.write_text("0043f083b5\nnosuchvideo\n")
    with pytest.raises(DatasetError, match=r"video list .*split\.txt names 1 video\(s\) .*'nosuchvideo'"):
        YTVISDataset(annotation, tmp_path, videos=split)
    with pytest.raises(DatasetError, match=r"has no video named 'other'"):
        YTVISDataset(annotation, tmp_path).load("other")


def test_missing_or_wrong_size_frame_image(tmp_path: Path) -> None:
    data = known_dataset()
    root = tmp_path / "JPEGImages"
    write_frames(root, data["videos"][0]["file_names"][:3])
    dataset = YTVISDataset(write_json(tmp_path / "a.json", data), root)
    with pytest.raises(DatasetError, match=r"frame image .*0043f083b5/00003\.jpg does not exist"):
        dataset.load("0043f083b5")
    write_frames(root, data["videos"][0]["file_names"][3:], height=H + 1)
    with pytest.raises(DatasetError, match=r"00003\.jpg is 9x10 \(HxW\) but .*a\.json gives the video's masks as 8x10"):
        dataset.load("0043f083b5")
    unchecked = YTVISDataset(tmp_path / "a.json", root, check_images=False)
    assert len(unchecked.load("0043f083b5").frames) == 4


def test_empty_masks_are_absent() -> None:
    empty = np.zeros((H, W), dtype=bool)
    assert decode_segmentation(rle_list(empty), H, W) is None
    assert decode_segmentation(rle_string(empty), H, W) is None
    assert decode_segmentation([], H, W) is None
    assert decode_segmentation(None, H, W) is None


@settings(max_examples=60, deadline=None)
@given(
    arrays(
        np.bool_,
        st.tuples(st.integers(1, 40), st.integers(1, 40)),
        elements=st.booleans(),
    )
)
def test_random_masks_round_trip_through_both_rle_forms(mask: np.ndarray) -> None:
    height, width = mask.shape
    expected = mask if mask.any() else None
    for encode in (rle_list, rle_string):
        got = decode_segmentation(encode(mask), height, width)
        if expected is None:
            assert got is None
        else:
            np.testing.assert_array_equal(got, expected)
    assert compressed_runs(rle_string(mask)["counts"]) == runs_of(mask)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(0, 3000), min_size=1, max_size=60).filter(lambda runs: sum(runs) > 0))
def test_compressed_runs_inverts_pycocotools(runs: list[int]) -> None:
    total = sum(runs)
    encoded = mask_util.frPyObjects({"size": [total, 1], "counts": runs}, total, 1)
    assert compressed_runs(encoded["counts"].decode("ascii")) == runs


numbers = st.one_of(st.integers(-50, 50), st.floats(allow_nan=True, allow_infinity=True), st.booleans(), st.text())
segmentations = st.one_of(
    st.none(),
    st.lists(st.lists(numbers, max_size=10), max_size=3),
    st.fixed_dictionaries(
        {
            "size": st.one_of(st.just([H, W]), st.lists(st.integers(-2, 12), max_size=3)),
            "counts": st.one_of(st.lists(st.integers(-5, 90), max_size=8), st.text(max_size=12), numbers),
        }
    ),
    numbers,
)


@settings(max_examples=200, deadline=None)
@given(segmentations)
def test_arbitrary_segmentations_decode_or_raise_dataset_error(segmentation) -> None:
    try:
        mask = decode_segmentation(segmentation, H, W)
    except DatasetError:
        return
    assert mask is None or (mask.dtype == np.bool_ and mask.shape == (H, W) and mask.any())


def test_read_video_list_format_and_errors(tmp_path: Path) -> None:
    path = tmp_path / "split.txt"
    path.write_text("a\n  # comment\n\nb # note\nc\n")
    assert read_video_list(path) == ["a", "b", "c"]
    path.write_text("a\nb c\n")
    with pytest.raises(DatasetError, match=r"split\.txt, line 2: expected one video name, got 'b c'"):
        read_video_list(path)
    path.write_text("a\nb\na\n")
    with pytest.raises(DatasetError, match=r"split\.txt, line 3: video 'a' is listed twice \(first on line 1\)"):
        read_video_list(path)
    path.write_text("# nothing\n\n")
    with pytest.raises(DatasetError, match=r"split\.txt: lists no video"):
        read_video_list(path)
    with pytest.raises(DatasetError, match=r"nope\.txt: no such file"):
        read_video_list(tmp_path / "nope.txt")


def test_select_orders_and_errors() -> None:
    assert select(["b", "a"], None, "src") == ["a", "b"]
    assert select(["b", "a"], ["b", "a"], "src") == ["b", "a"]
    with pytest.raises(DatasetError, match="listed more than once: a"):
        select(["a"], ["a", "a"], "src")
    with pytest.raises(DatasetError, match="video names must be strings"):
        select(["a"], [1], "src")


def test_video_union(tmp_path: Path) -> None:
    data = known_dataset()
    first = dict(data, videos=data["videos"][:1], annotations=data["annotations"][:2])
    second = dict(data, videos=data["videos"][1:], annotations=data["annotations"][2:])
    a = YTVISDataset(write_json(tmp_path / "a.json", first), tmp_path, check_images=False)
    b = YTVISDataset(write_json(tmp_path / "b.json", second), tmp_path, check_images=False)
    union = VideoUnion([a, b])
    assert isinstance(union, VideoDataset)
    assert union.names() == ["0043f083b5", "ffd7c15f47"] and len(union) == 2
    assert union.load("ffd7c15f47").frames[0].masks.keys() == {11}
    with pytest.raises(DatasetError, match=r"no part holds video 'x'"):
        union.load("x")
    with pytest.raises(DatasetError, match=r"video '0043f083b5' is in both"):
        VideoUnion([a, a])
    with pytest.raises(DatasetError, match="parts is empty"):
        VideoUnion([])


def test_union_parts_are_labelled_by_their_split_file(tmp_path: Path) -> None:
    """Two readers of one root apart by their split files (e.g. DAVIS-2016's training and validation videos) are
    named by them; without a split file a label two parts share is numbered."""
    annotation = write_json(tmp_path / "a.json", known_dataset())
    (tmp_path / "train.txt").write_text("0043f083b5\n")
    (tmp_path / "val.txt").write_text("ffd7c15f47\n")
    train, val = (
        YTVISDataset(annotation, tmp_path, videos=tmp_path / f, check_images=False) for f in ("train.txt", "val.txt")
    )
    assert (train.split_name, val.split_name) == ("train", "val")
    assert VideoUnion([train, val]).part_labels() == [f"YTVISDataset:{tmp_path.name}/{s}" for s in ("train", "val")]
    first, second = (
        YTVISDataset(annotation, tmp_path, videos=[n], check_images=False) for n in ("0043f083b5", "ffd7c15f47")
    )
    assert first.split_name is None
    assert VideoUnion([first, second]).part_labels() == [f"YTVISDataset:{tmp_path.name}#{i}" for i in (1, 2)]


def compose_data(tmp_path: Path, overrides: list[str]):
    conf = Path(airobject_pyg.__file__).parent / "conf"
    primary = tmp_path / "probe_config"
    primary.mkdir(exist_ok=True)
    (primary / "probe.yaml").write_text(
        f"defaults:\n  - data: ytvis\n  - _self_\nhydra:\n  searchpath:\n    - file://{conf}\n"
    )
    with initialize_config_dir(str(primary), version_base="1.3"):
        return compose("probe", overrides=overrides)


def write_tiny_set(annotation: Path, image_root: Path, videos: list[tuple[int, str]]) -> None:
    data = known_dataset()
    records = [video_record(vid, folder, 2) for vid, folder in videos]
    annotations = [{"id": 100 + vid, "video_id": vid, "segmentations": [rle_string(RECT), None]} for vid, _ in videos]
    annotation.parent.mkdir(parents=True, exist_ok=True)
    write_json(annotation, dict(data, videos=records, annotations=annotations))
    write_frames(image_root, [n for r in records for n in r["file_names"]])


def test_ytvis_config_composes_and_instantiates(tmp_path: Path) -> None:
    root = tmp_path / "ytvis"
    write_tiny_set(root / "train.json", root / "train" / "JPEGImages", [(1, "aaa"), (2, "bbb"), (3, "ccc")])
    (root / "splits").mkdir()
    (root / "splits" / "train.txt").write_text("aaa\nccc\n")
    (root / "splits" / "test.txt").write_text("bbb\n")
    cfg = compose_data(tmp_path, [f"data.root={root}"])
    assert cfg.data.name == "ytvis" and cfg.data.splits.val is None
    train, test = instantiate(cfg.data.splits.train), instantiate(cfg.data.splits.test)
    assert train.names() == ["aaa", "ccc"] and test.names() == ["bbb"]
    np.testing.assert_array_equal(test.load("bbb").frames[0].masks[102], RECT)
    val = (
        f"data.splits.val={{_target_: airobject_pyg.data.ytvis.YTVISDataset, annotation_file: {root}/train.json, "
        f"image_root: {root}/train/JPEGImages, videos: [ccc]}}"
    )
    assert instantiate(compose_data(tmp_path, [f"data.root={root}", val]).data.splits.val).names() == ["ccc"]


def test_ovis_config_composes_and_instantiates(tmp_path: Path) -> None:
    root = tmp_path / "ovis"
    write_tiny_set(root / "annotations_train.json", root / "train", [(4, "2592056"), (5, "2932104")])
    cfg = compose_data(tmp_path, ["data=ovis", f"data.root={root}"])
    assert cfg.data.name == "ovis" and set(cfg.data.splits) == {"test"}
    test = instantiate(cfg.data.splits.test)
    assert test.names() == ["2592056", "2932104"]
    assert test.load("2932104").frames[0].masks.keys() == {105}


def test_uvo_config_composes_and_instantiates(tmp_path: Path) -> None:
    root = tmp_path / "uvo"
    frames = root / "uvo_videos_dense_frames"
    write_tiny_set(root / "VideoDenseSet" / "UVO_video_train_dense.json", frames, [(1, "kinetics_a")])
    write_tiny_set(root / "VideoDenseSet" / "UVO_video_val_dense.json", frames, [(1, "kinetics_b")])
    cfg = compose_data(tmp_path, ["data=uvo", f"data.root={root}"])
    assert cfg.data.name == "uvo" and set(cfg.data.splits) == {"test"}
    test = instantiate(cfg.data.splits.test)
    assert test.names() == ["kinetics_a", "kinetics_b"]
    assert test.load("kinetics_b").frames[0].image_path == frames / "kinetics_b" / "00000.jpg"
