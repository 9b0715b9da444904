"""`scripts/outside_video.py`: the conversions of the outside-video sets, on tiny fixtures (no download), read back
by the package's readers with the masks the annotations describe."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest

from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.data.mot import MotBoxDataset

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "outside_video.py"


@pytest.fixture(scope="module")
def outside():
    spec = importlib.util.spec_from_file_location("outside_video", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_oriented_boxes_become_davis_palette_masks_with_their_track_ids(outside, tmp_path):
    """Known answer: a box given by its four corners (in MMOT's order) fills exactly its rectangle with its id; a
    rotated one (a diamond) holds its centre and not its bounding box's corners; the second frame has one object."""
    frames = tmp_path / "npy" / "seq"
    frames.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for number in (1, 2):
        np.save(frames / f"{number:06d}.npy", rng.integers(0, 255, (60, 80, 3), dtype=np.uint8))
    boxes = tmp_path / "seq.txt"
    boxes.write_text(
        "1,3,30,25,30,10,10,10,10,25,-1,0,1\n"  # x1,y1 .. x4,y4: the rectangle x 10-30, y 10-25
        "1,7,60,20,70,30,60,40,50,30,-1,0,0\n"  # a diamond around (60, 30)
        "2,3,30,25,30,10,10,10,10,25,-1,0,1\n"
    )
    dest = tmp_path / "davis"
    assert outside.mmot_to_davis(frames, boxes, dest) == 2
    video = DavisDataset(dest).load("seq")
    first, second = video.frames
    assert sorted(first.masks) == [3, 7] and sorted(second.masks) == [3]
    rows, cols = np.nonzero(first.masks[3])
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (10, 25, 10, 30)  # fillPoly includes the edges
    assert first.masks[3].sum() == 16 * 21
    diamond = first.masks[7]
    assert diamond[30, 60] and not diamond[20, 50] and not diamond[40, 70]
    np.testing.assert_array_equal(second.masks[3], first.masks[3])
    assert cv2.imread(str(dest / "JPEGImages" / "seq" / "00001.jpg")).shape == (60, 80, 3)

    boxes.write_text("1,255,30,25,30,10,10,10,10,25,-1,0,1\n")
    with pytest.raises(ValueError, match=r"track id 255 does not fit a palette PNG"):
        outside.mmot_to_davis(frames, boxes, tmp_path / "other")


def test_centre_points_become_mot_boxes_on_every_step_th_frame(outside, tmp_path):
    """Known answer: of 7 frames, step 3 keeps 1, 4 and 7 (renumbered 1-3); a centre (20, 20) with size 10 is the box
    x 15-24, y 15-24; one at (2, 30) is clipped at the left edge (x 0-6); each frame is the video's own."""
    video = tmp_path / "bugs.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 30, (64, 48))
    for i in range(7):
        writer.write(np.full((48, 64, 3), 30 * i, np.uint8))
    writer.release()
    points = tmp_path / "bugs.csv"
    lines = ["frame,id,x,y,width,height,confidence"]
    lines += [f"{t},1,{20 + t},20,-1,-1,1\n{t},2,2,30,-1,-1,1" for t in range(1, 8)]
    points.write_text("\n".join(lines) + "\n")
    dest = tmp_path / "mot" / "Bugs"
    assert outside.points_to_mot(video, points, dest, step=3, size=10) == 3
    loaded = MotBoxDataset(tmp_path / "mot").load("Bugs")
    assert len(loaded.frames) == 3
    for frame, t in zip(loaded.frames, (1, 4, 7), strict=True):
        assert sorted(frame.masks) == [1, 2]
        rows, cols = np.nonzero(frame.masks[1])
        assert (rows.min(), rows.max(), cols.min(), cols.max()) == (15, 24, 15 + t, 24 + t)
        rows, cols = np.nonzero(frame.masks[2])
        assert (rows.min(), rows.max(), cols.min(), cols.max()) == (25, 34, 0, 6)
        grey = cv2.imread(str(frame.image_path), cv2.IMREAD_GRAYSCALE)
        assert abs(float(grey.mean()) - 30 * (t - 1)) < 8  # the t-th frame of the video (lossy codecs)
