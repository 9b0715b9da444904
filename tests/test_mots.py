"""The MOTSChallenge / KITTI-MOTS reader: 16-bit instance PNGs (``class * 1000 + id``, 10000 ignore)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_data
from PIL import Image
from pycocotools import mask as rle_mask

from airobject_pyg.data.mots import IGNORE, MotsDataset, read_mots_png
from airobject_pyg.data.video import DatasetError


def write_sequence(root, name="0002", frames=3):
    (root / "images" / name).mkdir(parents=True)
    (root / "instances" / name).mkdir(parents=True)
    for t in range(1, frames + 1):
        Image.fromarray(np.full((6, 8, 3), 40 * t, np.uint8)).save(root / "images" / name / f"{t:06d}.jpg")
        labels = np.zeros((6, 8), np.uint16)
        labels[0:2, 0:3] = 2001
        labels[3:6, 4:8] = 1007 if t != 2 else 0
        labels[5, 0] = IGNORE
        Image.fromarray(labels).save(root / "instances" / name / f"{t:06d}.png")


def test_masks_are_the_instances_and_ignore_regions_belong_to_none(tmp_path):
    write_sequence(tmp_path)
    video = MotsDataset(tmp_path).load("0002")
    assert [sorted(f.masks) for f in video.frames] == [[1007, 2001], [2001], [1007, 2001]]
    assert video.frames[0].masks[2001].sum() == 6 and video.frames[0].masks[1007].sum() == 12
    assert not any(m[5, 0] for f in video.frames for m in f.masks.values())
    assert read_mots_png(tmp_path / "instances" / "0002" / "000001.png").dtype == np.int32


def test_bad_files_are_named(tmp_path):
    write_sequence(tmp_path)
    Image.fromarray(np.zeros((6, 8, 3), np.uint8)).save(tmp_path / "instances" / "0002" / "000003.png")
    with pytest.raises(DatasetError, match=r"000003.png: mode 'RGB', expected a 16-bit grey PNG"):
        MotsDataset(tmp_path).load("0002")
    with pytest.raises(DatasetError, match="MOTS dataset .* does not exist"):
        MotsDataset(tmp_path / "nowhere")


def test_the_png_masks_of_mots_0005_equal_its_rle_text():
    root = shared_data() / "mots_0005"
    if not root.is_dir():
        pytest.skip(f"{root} not found")
    video = MotsDataset(root).load("0005")
    assert len(video.frames) == 837 and (video.height, video.width) == (480, 640)
    lines = [line.split() for line in (root / "instances_txt" / "0005.txt").read_text().splitlines()]
    for t in (1, 400):
        rows = [r for r in lines if int(r[0]) == t and int(r[1]) != IGNORE]
        masks = video.frames[t - 1].masks
        assert sorted(masks) == sorted(int(r[1]) for r in rows)
        for r in rows:
            decoded = rle_mask.decode({"size": [int(r[3]), int(r[4])], "counts": r[5].encode()}).astype(bool)
            np.testing.assert_array_equal(masks[int(r[1])], decoded)
