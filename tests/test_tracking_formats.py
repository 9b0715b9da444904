"""The formats of the tracking field (issue 17): MOTS txt beside its PNGs (a tiny fixture and the shared
``mots_0005``), MOTChallenge boxes (the nearer box in front, ignore rows), both as ``track`` inputs, the MOTS txt
output scored by TrackEval's own MOTSChallenge scripts exactly as the package scores it (ignore regions included),
and TrackEval's sequence combination."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from conftest import compose_config, shared_data
from PIL import Image
from test_reliability_data import H, W, textured

from airobject_pyg import track
from airobject_pyg.data.mot import MotBoxDataset, box_masks, mot_rows
from airobject_pyg.data.mots import (
    IGNORE,
    MotsDataset,
    MotsTextDataset,
    decode_rle,
    encode_rle,
    read_mots_png,
    read_mots_text,
)
from airobject_pyg.data.video import DatasetError
from airobject_pyg.tracking import Association, Tracker
from airobject_pyg.tracking.evaluation import (
    combine,
    ground_truth,
    hidden_ids,
    sequence_data,
    sequence_metrics,
    trackeval_scores,
)
from airobject_pyg.tracking.regions import BoxMask
from airobject_pyg.tracking.video_io import open_video, read_masks

trackeval = pytest.importorskip("trackeval", reason="TrackEval is not installed: pip install --no-deps trackeval")


def mots_sequence(root, name="0002", frames=4):
    """A MOTS sequence in both forms: two pedestrians (one leaves in frame 2), one car, an ignore region."""
    (root / "images" / name).mkdir(parents=True)
    (root / "instances" / name).mkdir(parents=True)
    (root / "instances_txt").mkdir(exist_ok=True)
    lines = []
    for t in range(1, frames + 1):
        Image.fromarray(textured(t)).save(root / "images" / name / f"{t:06d}.jpg")
        labels = np.zeros((H, W), np.uint16)
        labels[10:60, 4 + 2 * t : 30 + 2 * t] = 2001
        labels[30:90, 70:100] = 2002 if t != 2 else 0
        labels[70:90, 10:40] = 1005
        labels[0:8, 100:128] = IGNORE
        Image.fromarray(labels).save(root / "instances" / name / f"{t:06d}.png")
        for value in sorted(set(np.unique(labels)) - {0}):
            cls = 10 if value == IGNORE else value // 1000
            lines.append(f"{t} {value} {cls} {H} {W} {encode_rle(labels == value)}")
    (root / "instances_txt" / f"{name}.txt").write_text("\n".join(lines) + "\n")
    return root


def test_the_mots_txt_gives_the_masks_and_ignore_regions_of_the_pngs(tmp_path):
    root = mots_sequence(tmp_path)
    png, txt = MotsDataset(root).load("0002"), MotsTextDataset(root).load("0002")
    assert [sorted(f.masks) for f in txt.frames] == [sorted(f.masks) for f in png.frames]
    assert sorted(txt.frames[1].masks) == [1005, 2001]
    for a, b in zip(png.frames, txt.frames):
        assert all(np.array_equal(a.masks[k], b.masks[k]) for k in a.masks)
    for t in range(4):
        a, b = MotsDataset(root).ignore_region("0002", t), MotsTextDataset(root).ignore_region("0002", t)
        assert np.array_equal(a, b) and a.sum() == 8 * 28
    assert MotsTextDataset(root).fingerprint("0002") != MotsDataset(root).fingerprint("0002")


def test_both_mots_readers_keep_every_other_frame_alike(tmp_path):
    root = mots_sequence(tmp_path, frames=5)
    full, png, txt = MotsDataset(root), MotsDataset(root, every=2), MotsTextDataset(root, every=2)
    kept = [f.image_path for f in full.load("0002").frames][::2]
    for reader in (png, txt):
        video = reader.load("0002")
        assert [f.image_path for f in video.frames] == kept
        assert reader.fingerprint("0002") != type(reader)(root).fingerprint("0002")
    for t, (a, b) in enumerate(zip(png.load("0002").frames, txt.load("0002").frames)):
        assert sorted(a.masks) == sorted(b.masks) and all(np.array_equal(a.masks[k], b.masks[k]) for k in a.masks)
        assert np.array_equal(png.ignore_region("0002", t), txt.ignore_region("0002", t))
        assert np.array_equal(png.ignore_region("0002", t), full.ignore_region("0002", 2 * t))
    with pytest.raises(DatasetError, match="every must be a positive int, got 0"):
        MotsTextDataset(root, every=0)


def test_bad_mots_txt_lines_are_named(tmp_path):
    root = mots_sequence(tmp_path)
    text = root / "instances_txt" / "0002.txt"
    good = text.read_text()
    text.write_text(good + "3 2009 2 96 128\n")
    with pytest.raises(
        DatasetError, match=r"0002\.txt, line 16: expected 'frame id class height width rle', got 5 fields"
    ):
        read_mots_text(text)
    text.write_text(good + "9 2009 2 96 128 PPP\n")
    with pytest.raises(DatasetError, match=r"frame 9 has no image in .*0002 \(frames 000001 \.\.\. 000004\)"):
        MotsTextDataset(root).load("0002")
    text.write_text(good.replace(" 96 128 ", " 96 127 ", 1))
    with pytest.raises(DatasetError, match=r"line 2: a 96x128 mask after 96x127 ones"):
        read_mots_text(text)
    with pytest.raises(DatasetError, match="malformed RLE"):
        decode_rle("~~", 2, 2, "here")
    with pytest.raises(DatasetError, match=r"RLE run lengths sum to 3, expected 2 x 2"):
        decode_rle(encode_rle(np.ones((1, 3), bool)), 2, 2, "here")


def test_the_shared_mots_sequence_reads_the_same_from_txt_and_pngs():
    root = shared_data() / "mots_0005"
    if not root.is_dir():
        pytest.skip(f"{root} not found")
    video = MotsTextDataset(root).load("0005")
    assert len(video.frames) == 837 and (video.height, video.width) == (480, 640)
    assert sum(len(f.masks) for f in video.frames) == 6570
    for t in (0, 399, 836):
        labels = read_mots_png(root / "instances" / "0005" / f"{t + 1:06d}.png")
        assert sorted(video.frames[t].masks) == sorted(int(v) for v in np.unique(labels) if v)
        assert all(np.array_equal(m, labels == k) for k, m in video.frames[t].masks.items())
        assert np.array_equal(
            MotsTextDataset(root).ignore_region("0005", t), MotsDataset(root).ignore_region("0005", t)
        )


# --- MOTChallenge boxes ------------------------------------------------------------------------------------------


def test_box_masks_put_the_nearer_box_in_front():
    far, near = (1, 1, 4, 4), (3, 2, 4, 4)  # 1-based corners: pixels [0, 4) and [2, 6) x [1, 5)
    masks = box_masks([far, near], (8, 8))
    assert masks[1][1:5, 2:6].all() and masks[1].sum() == 16  # its bottom edge is lower: in front
    assert masks[0].sum() == 16 - 2 * 3 and not (masks[0] & masks[1]).any()
    assert box_masks([(6, 6, 10, 10)], (8, 8))[0].sum() == 9  # clipped to the image
    assert not box_masks([(1, 1, 2, 2), (1, 1, 2, 3)], (8, 8))[0].any()  # hidden behind a nearer one


def test_mot_ground_truth_boxes_objects_and_ignore_rows(tmp_path):
    seq = tmp_path / "MOT17-02" / "img1"
    seq.mkdir(parents=True)
    for t in (1, 2):
        Image.fromarray(textured(t)).save(seq / f"{t:06d}.jpg")
    (tmp_path / "MOT17-02" / "gt").mkdir()
    rows = [
        "1,1,11,11,20,40,1,1,1.0",  # a pedestrian
        "1,2,61,11,20,40,0,1,1.0",  # conf 0: not scored, an ignore region
        "1,3,91,51,20,20,1,3,1.0",  # a car: left out
        "2,1,13,11,20,40,1,1,1.0",
        "2,4,31,11,20,60,1,7,1.0",  # a static person, in front of pedestrian 1: an ignore region
    ]
    (tmp_path / "MOT17-02" / "gt" / "gt.txt").write_text("\n".join(rows) + "\n")
    dataset = MotBoxDataset(tmp_path)
    video = dataset.load("MOT17-02")
    assert [sorted(f.masks) for f in video.frames] == [[1], [1]]
    assert video.frames[0].masks[1].sum() == 20 * 40
    assert video.frames[1].masks[1].sum() == 18 * 40  # the static person's box covers 2 columns of it
    assert dataset.ignore_region("MOT17-02", 0).sum() == 20 * 40
    assert dataset.ignore_region("MOT17-02", 1).sum() == 20 * 60
    (tmp_path / "MOT17-02" / "gt" / "gt.txt").write_text("1,1,2\n")
    with pytest.raises(DatasetError, match=r"gt\.txt, line 1: expected frame, id, left, top, width, height"):
        mot_rows(tmp_path / "MOT17-02" / "gt" / "gt.txt")


# --- as track inputs, and the MOTS txt output scored by TrackEval's own scripts -------------------------------


def test_mots_pngs_txt_and_mot_boxes_are_track_inputs(tmp_path):
    root = mots_sequence(tmp_path)
    frames = sorted((root / "images" / "0002").glob("*.jpg"))
    from_png = list(read_masks(root / "instances" / "0002", frames))
    from_txt = list(read_masks(root / "instances_txt" / "0002.txt", frames))
    assert [len(m) for m in from_png] == [len(m) for m in from_txt] == [3, 2, 3, 3]  # ignore regions left out
    assert all(any(np.array_equal(a, b) for b in txt) for png, txt in zip(from_png, from_txt) for a in png)
    det = tmp_path / "det.txt"
    det.write_text("1,-1,11,11,20,40,0.9\n1,-1,21,11,20,50,0.8\n3,-1,5,5,10,10,0.5\n")
    boxes = list(read_masks(det, frames))
    assert [len(m) for m in boxes] == [2, 0, 1, 0] and boxes[0][1].sum() == 20 * 50
    assert open_video(root / "images" / "0002", det).size == (H, W)
    det.write_text("7,-1,11,11,20,40,0.9\n")
    with pytest.raises(DatasetError, match=r"det\.txt: frame 7 is not a frame of .*0002 \(4 frames"):
        open_video(root / "images" / "0002", det)
    bad = tmp_path / "small.txt"
    bad.write_text(f"1 2001 2 10 10 {encode_rle(np.ones((10, 10), bool))}\n")
    with pytest.raises(DatasetError, match=r"small\.txt, line 1: a 10x10 mask, but the frames of .* are 96x128"):
        open_video(root / "images" / "0002", bad)


def official_mots_scores(tmp_path, gt_text, tracker_text, frames: int) -> dict:
    """TrackEval's own MOTSChallenge evaluation of one sequence (its files, its preprocessing, its combination)."""
    (tmp_path / "gt" / "seq" / "gt").mkdir(parents=True)
    (tmp_path / "gt" / "seq" / "gt" / "gt.txt").write_text(gt_text)
    (tmp_path / "trackers" / "ours" / "data").mkdir(parents=True)
    (tmp_path / "trackers" / "ours" / "data" / "seq.txt").write_text(tracker_text)
    dataset = trackeval.datasets.MOTSChallenge(
        {
            "GT_FOLDER": str(tmp_path / "gt"),
            "TRACKERS_FOLDER": str(tmp_path / "trackers"),
            "SEQ_INFO": {"seq": frames},
            "SKIP_SPLIT_FOL": True,
            "PRINT_CONFIG": False,
        }
    )
    options = ("PRINT_RESULTS", "PRINT_CONFIG", "OUTPUT_SUMMARY", "OUTPUT_DETAILED", "PLOT_CURVES", "USE_PARALLEL")
    evaluator = trackeval.Evaluator({**{k: False for k in options}, "TIME_PROGRESS": False})
    metrics = [trackeval.metrics.HOTA({"PRINT_CONFIG": False}), trackeval.metrics.Identity({"PRINT_CONFIG": False})]
    results, _ = evaluator.evaluate([dataset], metrics)
    r = results["MOTSChallenge"]["ours"]["COMBINED_SEQ"]["pedestrian"]
    return {
        "HOTA": 100 * np.mean(r["HOTA"]["HOTA"]),
        "AssA": 100 * np.mean(r["HOTA"]["AssA"]),
        "IDF1": 100 * r["Identity"]["IDF1"],
    }


def test_the_mots_txt_of_a_track_run_scores_as_trackeval_scores_it(tmp_path, tiny_home, caplog):
    root = mots_sequence(tmp_path / "data", frames=6)
    frames, masks = root / "images" / "0002", root / "instances_txt" / "0002.txt"
    # A mask matched to no ground truth, mostly inside the ignore region: TrackEval leaves it out.
    extra = np.zeros((H, W), bool)
    extra[0:6, 104:120] = True
    text = masks.read_text() + f"3 9999 2 {H} {W} {encode_rle(extra)}\n"
    (root / "input.txt").write_text(text)
    cfg = compose_config(
        "track",
        [f"video={frames}", f"masks={root / 'input.txt'}", "method=iou", "video_out=false"],
        tmp_path / "run",
        tiny_home,
    )
    with caplog.at_level(logging.INFO):
        record = track.main(cfg)
    ours_txt = (tmp_path / "run" / "tracks.txt").read_text()
    assert len(ours_txt.splitlines()) == sum(len(o["frames"]) for o in record["objects"].values())
    assert json.loads((tmp_path / "run" / "tracks.json").read_text())["objects"].keys() == record["objects"].keys()
    gt_lines = [line for line in masks.read_text().splitlines() if int(line.split()[2]) in (2, 10)]
    official = official_mots_scores(tmp_path / "eval", "\n".join(gt_lines) + "\n", ours_txt, 6)
    # The package's scoring of the same masks (ground truth: pedestrians, with the ignore regions).
    dataset = MotsTextDataset(root)
    truth = ground_truth(dataset, source="s")["0002"]
    pedestrians = [[(i, m) for i, m in f.objects if i[2] // 1000 == 2] for f in truth]
    table = read_mots_text(tmp_path / "run" / "tracks.txt")
    tracked = [[(o.id, BoxMask.from_mask(o.decode(root))) for o in table.get(t + 1, [])] for t in range(6)]
    ours = trackeval_scores(
        [[i for i, _ in f] for f in pedestrians],
        [[m for _, m in f] for f in pedestrians],
        [[i for i, _ in f] for f in tracked],
        [[m for _, m in f] for f in tracked],
        [f.ignore for f in truth],
    )
    for key in ("HOTA", "AssA", "IDF1"):
        assert ours[key] == pytest.approx(official[key], abs=1e-9), (ours, official)
    assert ours["HOTA"] < 100  # the car is a tracker mask of no pedestrian


def test_ids_above_255_go_into_the_mots_txt_and_read_back(tmp_path):
    from airobject_pyg.tracking.video_io import id_labels, mots_lines

    masks = [np.zeros((H, W), bool) for _ in range(2)]
    masks[0][:10, :10] = masks[1][20:30, 20:30] = True
    labels = id_labels(masks, [300, 70000 - 4465], (H, W))
    assert labels.dtype == np.uint16
    (tmp_path / "ids.txt").write_text("\n".join(mots_lines(5, labels, 2)) + "\n")
    table = read_mots_text(tmp_path / "ids.txt")
    assert sorted(o.id for o in table[5]) == [300, 65535]
    assert all(np.array_equal(o.decode(tmp_path), labels == o.id) for o in table[5])


# --- TrackEval's combination of sequences ------------------------------------------------------------------------


def test_sequences_combine_as_trackeval_combines_them():
    hota_metric, identity_metric = trackeval.metrics.HOTA(), trackeval.metrics.Identity()
    rng = np.random.default_rng(0)
    results, weights = [], []
    for length, objects in ((5, 2), (30, 4)):  # a short easy sequence and a long one with swaps
        row = [
            BoxMask.from_mask(np.pad(np.ones((8, 8), bool), ((10, 62), (1 + 16 * k, 111 - 16 * k))))
            for k in range(objects)
        ]
        truth = [row] * length
        gt_ids = [list(range(objects))] * length
        tracker_ids = [
            list(rng.permutation(objects) + 1) if t % 7 == 3 else list(range(1, objects + 1)) for t in range(length)
        ]
        data = sequence_data(gt_ids, tracker_ids, truth, truth)
        results.append(sequence_metrics(data))
        weights.append(data["num_gt_dets"])
    combined = combine(results)
    named = {str(k): r for k, r in enumerate(results)}
    reference_hota = hota_metric.combine_sequences({k: r["HOTA"] for k, r in named.items()})
    reference_idf1 = identity_metric.combine_sequences({k: r["Identity"] for k, r in named.items()})
    assert combined["HOTA"] == pytest.approx(100 * np.mean(reference_hota["HOTA"]))
    assert combined["AssA"] == pytest.approx(100 * np.mean(reference_hota["AssA"]))
    assert combined["IDF1"] == pytest.approx(100 * reference_idf1["IDF1"])
    weighted = np.average([100 * np.mean(r["HOTA"]["HOTA"]) for r in results], weights=weights)
    assert abs(combined["HOTA"] - weighted) > 0.1  # what averaging per-sequence scores by detections gave


def test_hidden_ids_and_a_tracker_round_trip_on_mots_frames(tmp_path):
    root = mots_sequence(tmp_path, frames=6)
    truth = ground_truth(MotsTextDataset(root), source="s")["0002"]
    frames = hidden_ids(truth, seed=1)
    tracker = Tracker(None, None, None, method="iou", association=Association(iou_gate=0.3))
    predicted = [tracker.assign(masks, [None] * len(masks)) for _, masks in frames]
    scores = trackeval_scores([i for i, _ in frames], [m for _, m in frames], predicted, [m for _, m in frames])
    assert scores["DetA"] == pytest.approx(100) and scores["identities"] == 3 == scores["objects"]
