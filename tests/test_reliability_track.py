"""`track`, `memory` and `track_eval` (issue 18): every input checked before the first frame, outputs that never
mix runs, nothing half-written, natural frame order, results printed before they are written.

Each refusal is checked to come before any frame is tracked (`no_frames`) and to leave nothing behind."""

from __future__ import annotations

import ast
import dataclasses
import errno
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from conftest import compose_config
from PIL import Image
from test_reliability_data import H, W, boxes, davis_layout, textured

import airobject_pyg
from airobject_pyg import memory, track, track_eval
from airobject_pyg.checks import CheckpointError, ConfigError
from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.data.pretrain.sources import UnlabelledVideos
from airobject_pyg.data.video import DatasetError
from airobject_pyg.io import STALE_TMP_SECONDS, leftovers
from airobject_pyg.tracking import Association, Tracker
from airobject_pyg.tracking.evaluation import ground_truth
from airobject_pyg.tracking.factory import load_model, make_tracker
from airobject_pyg.tracking.memory import MemoryFileError, ObjectMemory
from airobject_pyg.tracking.video_io import PALETTE, AnnotatedVideo, open_video, read_ids, write_ids

ENTRY_POINTS = ("train", "evaluate", "extract", "report", "track", "memory", "track_eval")


# --- fixtures and helpers ----------------------------------------------------------------------------------------


@pytest.fixture
def no_frames(monkeypatch):
    """Fail the test if a frame is tracked: the refusals under test must come first."""

    def refuse(*args, **kwargs):
        raise AssertionError("a frame was tracked before the refusal")

    monkeypatch.setattr(Tracker, "step", refuse)
    monkeypatch.setattr(Tracker, "observe", refuse)


def _can_write(folder: Path) -> bool:
    try:
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


@pytest.fixture
def read_only():
    """``read_only(folder)``: the folder made unwritable (mode 0o555; for root, which ignores modes, the immutable
    attribute as well), restored afterwards; the test is skipped where neither works."""
    made, immutable = [], []

    def make(folder: Path) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        folder.chmod(0o555)
        made.append(folder)
        chattr = _can_write(folder) and shutil.which("chattr")
        if chattr and subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode == 0:
            immutable.append(folder)
        if _can_write(folder):
            pytest.skip("no way to make a folder read-only here (root, and chattr +i is refused)")
        return folder

    yield make
    for folder in immutable:
        subprocess.run(["chattr", "-i", str(folder)], check=True)
    for folder in made:
        folder.chmod(0o755)


def labels_png(path: Path, labels: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    image = Image.fromarray(labels.astype(np.uint8), mode="P")
    image.putpalette(PALETTE.flatten().tolist())
    image.save(path)


def video(tmp_path: Path, frames: int = 8, objects: int = 2) -> tuple[Path, Path]:
    """A tiny DAVIS-layout video: its frames folder and masks folder."""
    root = davis_layout(tmp_path / "davis", videos=("v",), frames=frames, objects=objects)
    return root / "JPEGImages" / "v", root / "Annotations" / "v"


def track_config(tmp_path: Path, home: Path, frames: Path, masks: Path, *overrides: str, run: str = "run"):
    return compose_config("track", [f"video={frames}", f"masks={masks}", *overrides], tmp_path / run, home)


def contents(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")) if folder.exists() else []


def refused_track(tmp_path, home, frames, masks, *overrides, error=ConfigError, match=""):
    """Run ``track``, expect the refusal, and check that the run folder stays empty."""
    with pytest.raises(error, match=match):
        track.main(track_config(tmp_path, home, frames, masks, *overrides))
    assert contents(tmp_path / "run") == []


# --- 1. one check before any work: frames and masks agree --------------------------------------------------------


def test_masks_for_fewer_frames_or_none_are_refused_before_work(tmp_path, tiny_home, no_frames):
    frames, masks = video(tmp_path)
    for t in (5, 6, 7):
        (masks / f"{t:05d}.png").unlink()
    match = r"3 of 8 frames have no mask PNG \(first: 00005\.jpg.*missing_masks=empty"
    refused_track(tmp_path, tiny_home, frames, masks, "method=iou", error=DatasetError, match=match)
    for png in masks.iterdir():
        png.unlink()
    for missing in ("error", "empty"):  # an empty masks folder is a mistake whatever missing_masks says
        options = ["method=iou", f"missing_masks={missing}"]
        refused_track(tmp_path, tiny_home, frames, masks, *options, error=DatasetError, match="holds no mask PNG")


def test_missing_masks_empty_tracks_those_frames_without_objects_and_says_so_first(tmp_path, tiny_home, caplog):
    frames, masks = video(tmp_path)
    for t in (5, 6, 7):
        (masks / f"{t:05d}.png").unlink()
    cfg = track_config(tmp_path, tiny_home, frames, masks, "method=iou", "missing_masks=empty", "video_out=false")
    with caplog.at_level(logging.WARNING):
        record = track.main(cfg)
    assert "3 of 8 frames have no mask file" in caplog.text
    assert {tuple(o["frames"]) for o in record["objects"].values()} == {(0, 1, 2, 3, 4)}
    assert len(list((tmp_path / "run" / "ids").iterdir())) == 8
    assert not read_ids(tmp_path / "run" / "ids" / "00006.png").any()


def test_mask_pngs_of_frames_the_video_lacks_are_refused(tmp_path, tiny_home, no_frames):
    frames, masks = video(tmp_path, frames=5)
    shutil.copy(masks / "00000.png", masks / "00005.png")
    shutil.copy(masks / "00000.png", masks / "00006.png")
    match = r"2 PNGs belong to no frame .* \(first: 00005\.png; its 5 frames are 00000\.jpg \.\.\. 00004\.jpg\)"
    refused_track(tmp_path, tiny_home, frames, masks, "method=iou", error=DatasetError, match=match)


def test_a_mask_or_a_frame_of_another_size_is_named_before_work(tmp_path, tiny_home, no_frames):
    frames, masks = video(tmp_path, frames=5)
    small = cv2.resize(read_ids(masks / "00003.png").astype(np.uint8), (W // 2, H // 2), cv2.INTER_NEAREST)
    labels_png(masks / "00003.png", small)
    match = rf"mask .*00003\.png is {H // 2}x{W // 2} \(HxW\) but its frame .*00003\.jpg is {H}x{W}"
    refused_track(tmp_path, tiny_home, frames, masks, "method=iou", error=DatasetError, match=match)
    frames, masks = video(tmp_path / "b", frames=5)
    cv2.imwrite(str(frames / "00002.jpg"), cv2.resize(textured(2), (W // 2, H // 2)))
    match = rf"frame .*00002\.jpg is {H // 2}x{W // 2} \(HxW\) but .*00000\.jpg is {H}x{W}"
    refused_track(tmp_path, tiny_home, frames, masks, "method=iou", error=DatasetError, match=match)
    frames, _ = video(tmp_path / "c", frames=5)
    stack = np.zeros((5, 1, H, W // 2), bool)  # an .npz of another width
    np.savez(tmp_path / "m.npz", masks=stack)
    match = rf"masks is \[5, 1, {H}, {W // 2}\], expected \[5, K, {H}, {W}\]"
    refused_track(tmp_path, tiny_home, frames, tmp_path / "m.npz", "method=iou", error=DatasetError, match=match)


def test_a_truncated_frame_and_repeated_frame_names_are_refused_before_work(tmp_path, tiny_home, no_frames):
    frames, masks = video(tmp_path, frames=4)
    data = (frames / "00003.jpg").read_bytes()
    (frames / "00003.jpg").write_bytes(data[: len(data) // 2])
    match = r"frame .*00003\.jpg: it is a truncated JPEG"
    refused_track(tmp_path, tiny_home, frames, masks, "method=iou", error=DatasetError, match=match)
    (frames / "00003.jpg").write_bytes(data)
    shutil.copy(frames / "00001.jpg", frames / "00001.jpeg")
    match = r"frame names repeat with another suffix \(first: '00001'\)"
    refused_track(tmp_path, tiny_home, frames, masks, "method=iou", error=DatasetError, match=match)


def test_a_youtube_vis_json_must_list_the_folders_frames(tmp_path, tiny_home, no_frames):
    from test_reliability_data import ytvis_layout

    root = ytvis_layout(tmp_path / "yt")
    frames = root / "train" / "JPEGImages" / "a"
    checked = open_video(frames, root / "train.json")
    assert len(checked) == 5 and checked.size == (H, W) and [len(m) for _, m in checked] == [2] * 5
    (frames / "00004.jpg").unlink()
    match = r"video 'a' lists 5 frames \(00000\.jpg \.\.\. 00004\.jpg\), the folder .* holds 4"
    refused_track(tmp_path, tiny_home, frames, root / "train.json", "method=iou", error=DatasetError, match=match)


def test_a_video_file_is_refused_with_how_to_extract_its_frames(tmp_path, tiny_home, no_frames):
    clip = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"mp4v"), 10, (W, H))
    writer.write(textured(0))
    writer.release()
    _, masks = video(tmp_path, frames=1)
    match = r"clip\.mp4 is a video file; the tracker reads a folder of \.jpg frames: extract them first, e\.g\. ffmpeg"
    refused_track(tmp_path, tiny_home, clip, masks, "method=iou", error=DatasetError, match=match)


BAD_VALUES = [
    ("fps=0", r"fps must be a number > 0, got 0"),
    ("fps=-5", r"fps must be a number > 0, got -5"),
    ("fps=fast", r"fps must be a number > 0, got 'fast'"),
    ("video_out=no", r"video_out must be true or false, got 'no'"),
    ("video_out=maybe", r"video_out must be true or false, got 'maybe'"),
    ("association.reid_threshold=1.5", r"association.reid_threshold must be a number in \[-1.0, 1.0\], got 1.5"),
    ("association.cosine_gate=-2", r"association.cosine_gate must be a number in \[-1.0, 1.0\], got -2"),
    ("association.iou_weight=2", r"association.iou_weight must be a number in \[0.0, 1.0\], got 2"),
    ("association.iou_gate=0", r"association.iou_gate must be a number in \(0.0, 1.0\], got 0"),
    ("association.reid_iou_gate=0", r"association.reid_iou_gate must be a number in \(0.0, 1.0\], got 0"),
    ("association.blind_iou_gate=1.5", r"association.blind_iou_gate must be a number in \(0.0, 1.0\], got 1.5"),
    ("association.overlap=centre", r"association.overlap must be one of \('mask', 'box'\), got 'centre'"),
    ("association.max_age=-1", r"association.max_age must be an integer >= 0, got -1"),
    ("association.min_hits=0", r"association.min_hits must be an integer >= 1, got 0"),
    ("association.reid_frames=-1", r"association.reid_frames must be an integer >= 0, got -1"),
    (
        "association.start_without_descriptor=yes",
        r"association.start_without_descriptor must be true or false, got 'yes'",
    ),
    ("mots_class=0", r"mots_class must be an integer >= 1, got 0"),
    ("window=0", r"window must be an integer >= 1, got 0"),
    ("min_keypoints=2.5", r"min_keypoints must be an integer >= 1, got 2.5"),
    ("bf16=yes", r"bf16 must be true or false, got 'yes'"),
    ("overwrite=1", r"overwrite must be true or false, got 1"),
    ("missing_masks=skip", r"missing_masks must be one of \('error', 'empty'\), got 'skip'"),
    ("method=nearest", r"method must be one of .*, got 'nearest'"),
    ("device=tpu0", r"device must be a torch device .*, got 'tpu0'"),
]


@pytest.mark.parametrize(("override", "match"), BAD_VALUES, ids=[b[0] for b in BAD_VALUES])
def test_values_out_of_range_or_of_the_wrong_type_are_refused_before_work(
    override, match, checkpoint, tmp_path, tiny_home, no_frames
):
    frames, masks = video(tmp_path, frames=2)
    refused_track(tmp_path, tiny_home, frames, masks, f"checkpoint={checkpoint}", override, match=match)


def test_the_checkpoint_is_checked_for_the_method_before_work(checkpoint, tmp_path, tiny_home, no_frames):
    frames, masks = video(tmp_path, frames=2)
    stage1 = checkpoint.parents[1] / "stage1" / "last.ckpt"
    match = r"is a stage 1 \(frame model\) checkpoint; method=temporal needs a stage 2"
    refused_track(tmp_path, tiny_home, frames, masks, f"checkpoint={stage1}", error=CheckpointError, match=match)
    refused_track(tmp_path, tiny_home, frames, masks, "method=temporal", match=r"method=temporal needs checkpoint=")
    (tmp_path / "empty.ckpt").touch()
    match = r"empty\.ckpt is empty \(0 bytes\)"
    refused_track(
        tmp_path, tiny_home, frames, masks, f"checkpoint={tmp_path / 'empty.ckpt'}", error=CheckpointError, match=match
    )
    if not torch.cuda.is_available():
        match = r"device=cuda, but no CUDA device is available here"
        refused_track(tmp_path, tiny_home, frames, masks, f"checkpoint={checkpoint}", "device=cuda", match=match)


def test_an_unwritable_run_folder_is_refused_before_work(tmp_path, tiny_home, read_only, no_frames):
    frames, masks = video(tmp_path, frames=2)
    run = read_only(tmp_path / "run")
    with pytest.raises(ConfigError, match=r"run folder \(paths\.output_dir\) .*run cannot be written"):
        track.main(track_config(tmp_path, tiny_home, frames, masks, "method=iou"))
    assert contents(run) == []


# --- 2. outputs that never mix runs, nothing half-written -------------------------------------------------------


def test_a_run_folder_holding_an_earlier_run_is_refused_or_replaced_with_overwrite(tmp_path, tiny_home, monkeypatch):
    frames, masks = video(tmp_path, frames=8)
    track.main(track_config(tmp_path, tiny_home, frames, masks, "method=iou"))
    short, short_masks = video(tmp_path / "short", frames=3)
    with monkeypatch.context() as guard:
        guard.setattr(Tracker, "step", lambda *a: pytest.fail("a frame was tracked before the refusal"))
        match = r"earlier run \(ids/ \(8 files\), tracks\.txt, tracks\.json, tracks\.mp4\).*overwrite=true"
        with pytest.raises(ConfigError, match=match):
            track.main(track_config(tmp_path, tiny_home, short, short_masks, "method=iou"))
    assert len(list((tmp_path / "run" / "ids").iterdir())) == 8  # untouched
    track.main(track_config(tmp_path, tiny_home, short, short_masks, "method=iou", "overwrite=true", "video_out=false"))
    run = tmp_path / "run"
    assert contents(run) == ["ids", "ids/00000.png", "ids/00001.png", "ids/00002.png", "tracks.json", "tracks.txt"]
    assert json.loads((run / "tracks.json").read_text())["video"] == str(short)


def test_an_interrupted_track_removes_what_it_wrote_and_a_killed_ones_leftovers_are_found(
    tmp_path, tiny_home, monkeypatch
):
    frames, masks = video(tmp_path, frames=6)
    step, calls = Tracker.step, []

    def interrupted(self, image, frame_masks, colour=None):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt  # Ctrl-C at the fourth frame
        return step(self, image, frame_masks, colour)

    monkeypatch.setattr(Tracker, "step", interrupted)
    with pytest.raises(KeyboardInterrupt):
        track.main(track_config(tmp_path, tiny_home, frames, masks, "method=iou"))
    assert contents(tmp_path / "run") == []  # no ids/, no tracks.json, no .tracks.mp4.*.tmp.mp4
    monkeypatch.setattr(Tracker, "step", step)
    killed = tmp_path / "run" / ".tracks.mp4.k1ll3d.tmp.mp4"  # what a SIGKILL leaves: the video's temporary file
    killed.touch()
    assert leftovers(tmp_path / "run" / "tracks.mp4") == [killed]
    with pytest.raises(ConfigError, match=r"earlier run \(\.tracks\.mp4\.k1ll3d\.tmp\.mp4\)"):
        track.main(track_config(tmp_path, tiny_home, frames, masks, "method=iou"))
    track.main(track_config(tmp_path, tiny_home, frames, masks, "method=iou", "overwrite=true"))
    assert not killed.exists() and (tmp_path / "run" / "tracks.mp4").stat().st_size > 0


def test_the_annotated_video_is_written_beside_and_moved_into_place(tmp_path):
    path = tmp_path / "out" / "tracks.mp4"
    with AnnotatedVideo(path, (H, W), fps=5) as annotated:
        (tmp,) = leftovers(path)
        assert tmp.name.startswith(".tracks.mp4.") and tmp.name.endswith(".tmp.mp4")
        annotated.add(textured(0), list(boxes(2).values()), [1, 2])
        with pytest.raises(ValueError, match=rf"a frame is \({H // 2}, {W // 2}\), the video \({H}, {W}\)"):
            annotated.add(textured(1)[: H // 2, : W // 2], [], [])
    assert path.stat().st_size > 0 and leftovers(path) == []
    with pytest.raises(RuntimeError), AnnotatedVideo(tmp_path / "b.mp4", (H, W)) as annotated:
        annotated.add(textured(0), [], [])
        raise RuntimeError("the tracker failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with pytest.raises(ValueError, match="fps must be a number > 0, got 0"):
        AnnotatedVideo(path, (H, W), fps=0)


def test_more_than_254_identities_are_written_as_16_bit_pngs_and_read_back(tmp_path, tiny_home):
    masks = list(boxes(2).values())
    write_ids(tmp_path / "a.png", masks, [254, 3], (H, W))
    write_ids(tmp_path / "b.png", masks, [255, 3], (H, W))  # 255 is DAVIS's void in a palette PNG
    write_ids(tmp_path / "c.png", masks, [300, 70], (H, W))
    assert Image.open(tmp_path / "a.png").mode == "P" and Image.open(tmp_path / "b.png").mode.startswith("I")
    for name, ids in (("a", [254, 3]), ("b", [255, 3]), ("c", [300, 70])):
        labels = read_ids(tmp_path / f"{name}.png")
        assert [int(labels[m].min()) for m in masks] == ids and [int(labels[m].max()) for m in masks] == ids
        assert set(np.unique(labels)) == {0, *ids}
    with pytest.raises(ValueError, match="identity 70000 does not fit a 16-bit PNG"):
        write_ids(tmp_path / "d.png", masks, [70000, 1], (H, W))
    # A run that makes 300 identities (100 objects per frame that never overlap their previous positions).
    frames = tmp_path / "frames"
    frames.mkdir()
    stack = np.zeros((3, 100, H, W), bool)
    for t in range(3):
        cv2.imwrite(str(frames / f"{t:05d}.jpg"), textured(t))
        for k in range(100):
            y, x = 9 * (k // 10) + 3 * t, 12 * (k % 10) + 3 * t
            stack[t, k, y : y + 3, x : x + 3] = True
    np.savez(tmp_path / "m.npz", masks=stack)
    cfg = track_config(tmp_path, tiny_home, frames, tmp_path / "m.npz", "method=iou", "association.iou_gate=0.5")
    record = track.main(cfg)
    assert len(record["objects"]) == 300
    last = read_ids(tmp_path / "run" / "ids" / "00002.png")
    assert sorted(int(last[m].max()) for m in stack[2]) == list(range(201, 301))


def test_bf16_reaches_the_frame_model(checkpoint, tmp_path, tiny_home):
    image = cv2.cvtColor(textured(0), cv2.COLOR_BGR2GRAY)
    seen = []
    for bf16 in (False, True):
        cfg = compose_config(
            "track",
            [f"checkpoint={checkpoint}", "video=x", "masks=y", f"bf16={str(bf16).lower()}"],
            tmp_path / "o",
            tiny_home,
        )
        tracker = make_tracker(cfg)
        assert tracker.describer.bf16 is bf16 and load_model(checkpoint, bf16=bf16).describer.bf16 is bf16
        hook = tracker.describer.frame_model.register_forward_pre_hook(
            lambda module, args: seen.append((torch.is_autocast_enabled("cpu"), torch.get_autocast_dtype("cpu")))
        )
        observed = tracker.observe(image, list(boxes(2).values()))
        hook.remove()
        assert all(o is not None for o in observed)
    assert [enabled for enabled, _ in seen] == [False, True] and seen[1][1] == torch.bfloat16


def test_a_graph_choice_reaches_a_checkpoints_tracker(checkpoint, tmp_path, tiny_home):
    """``graph=complete`` with a checkpoint builds complete graphs (it was read only without one); without a choice
    the checkpoint's own graph (Delaunay)."""
    topologies = {}
    for extra in ([], ["graph=complete"]):
        overrides = [f"checkpoint={checkpoint}", "video=x", "masks=y", *extra]
        tracker = make_tracker(compose_config("track", overrides, tmp_path / "o", tiny_home))
        topologies[tuple(extra)] = tracker.builder.topology
        observed = tracker.observe(cv2.cvtColor(textured(0), cv2.COLOR_BGR2GRAY), list(boxes(2).values()))
        assert all(o is not None for o in observed)
    assert topologies == {(): "delaunay", ("graph=complete",): "complete"}


# --- 3. natural frame order ---------------------------------------------------------------------------------------


def test_frames_img1_to_img12_play_in_natural_order_everywhere(tmp_path, tiny_home):
    names = [f"img{t}" for t in range(1, 13)]
    root = tmp_path / "davis"
    for t, name in enumerate(names):  # a box moving 4 px a frame: it overlaps the previous frame's only
        labels = np.zeros((H, W), np.uint8)
        labels[20:36, 4 + 4 * t : 20 + 4 * t] = 1
        (root / "JPEGImages" / "v").mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / "JPEGImages" / "v" / f"{name}.jpg"), textured(t))
        labels_png(root / "Annotations" / "v" / f"{name}.png", labels)
    frames, masks = root / "JPEGImages" / "v", root / "Annotations" / "v"
    assert [p.stem for p in open_video(frames, masks).frames] == names
    assert [f.image_path.stem for f in DavisDataset(root).load("v").frames] == names
    assert [f.image_path.stem for f in UnlabelledVideos(root / "JPEGImages").load("v").frames] == names
    record = track.main(track_config(tmp_path, tiny_home, frames, masks, "method=iou"))
    assert {k: o["frames"] for k, o in record["objects"].items()} == {"1": list(range(12))}  # one object, in order


# --- the memory ---------------------------------------------------------------------------------------------------


def memory_config(tmp_path, home, command, mem, videos, masks, *overrides, run="run"):
    video_list = f"[{','.join(str(v) for v in videos)}]" if isinstance(videos, list) else str(videos)
    masks_list = f"[{','.join(str(m) for m in masks)}]" if isinstance(masks, list) else str(masks)
    overrides = [f"command={command}", f"memory={mem}", f"video={video_list}", f"masks={masks_list}", *overrides]
    return compose_config("memory", overrides, tmp_path / run, home)


@pytest.fixture(scope="module")
def built(checkpoint, tmp_path_factory, tiny_home):
    """A memory of one tiny video (3 objects): its file and the video."""
    tmp = tmp_path_factory.mktemp("memory")
    frames, masks = video(tmp, frames=4, objects=3)
    mem = tmp / "store" / "objects.npz"
    ckpt = f"checkpoint={checkpoint}"
    memory.main(memory_config(tmp, tiny_home, "build", mem, frames, masks, ckpt, "association.reid_threshold=0.3"))
    return mem, frames, masks


def test_a_memory_records_its_checkpoint_and_a_query_with_other_weights_or_width_is_refused(
    built, checkpoint, tmp_path, tiny_home, no_frames
):
    mem, frames, masks = built
    stored = ObjectMemory.load(mem)
    assert (
        stored.built_with["sha1"] == airobject_pyg.io.file_sha1(checkpoint)
        and stored.built_with["method"] == "temporal"
    )
    other = torch.load(checkpoint, map_location="cpu", weights_only=False)
    name = next(k for k, v in other["state_dict"].items() if v.is_floating_point())
    other["state_dict"][name] = other["state_dict"][name] + 0.01  # same width, other weights
    torch.save(other, tmp_path / "other.ckpt")
    match = (
        r"was built with checkpoint .*last\.ckpt \(SHA-1 [0-9a-f]{40}, 64-D descriptors\), but checkpoint=.*other\.ckpt"
    )
    with pytest.raises(ConfigError, match=match):
        memory.main(
            memory_config(tmp_path, tiny_home, "query", mem, frames, masks, f"checkpoint={tmp_path / 'other.ckpt'}")
        )
    wide = ObjectMemory(32, built_with={"checkpoint": "wide.ckpt", "sha1": "0" * 40, "method": "temporal"})
    wide.add(np.eye(32)[:2], [{"id": 1}, {"id": 2}])
    wide.save(tmp_path / "wide.npz")
    with pytest.raises(ConfigError, match=r"wide\.ckpt \(SHA-1 0{40}, 32-D descriptors\)"):
        memory.main(
            memory_config(
                tmp_path, tiny_home, "query", tmp_path / "wide.npz", frames, masks, f"checkpoint={checkpoint}"
            )
        )
    match = r"holds method=temporal descriptors, but method=single_frame"
    with pytest.raises(ConfigError, match=match):
        memory.main(
            memory_config(
                tmp_path, tiny_home, "query", mem, frames, masks, f"checkpoint={checkpoint}", "method=single_frame"
            )
        )
    assert contents(tmp_path / "run") == []


@pytest.mark.parametrize("index", ["exact", "faiss"])
def test_k_below_one_is_refused(index, built, checkpoint, tmp_path, tiny_home, no_frames):
    if index == "faiss":
        pytest.importorskip("faiss", reason="faiss-cpu is not installed: pip install -e '.[tracking]'")
    store = ObjectMemory(4, index)
    store.add(np.eye(4), [{"id": i} for i in range(4)])
    for k in (-1, 0):
        with pytest.raises(ValueError, match=f"k must be an integer >= 1, got {k}"):
            store.query(np.eye(4)[:1], k=k)
    mem, frames, masks = built
    cfg = memory_config(
        tmp_path, tiny_home, "query", mem, frames, masks, f"checkpoint={checkpoint}", "k=-1", f"index={index}"
    )
    with pytest.raises(ConfigError, match="k must be an integer >= 1, got -1"):
        memory.main(cfg)


def test_build_checks_every_video_and_where_the_memory_goes_before_work(
    checkpoint, tmp_path, tiny_home, read_only, no_frames
):
    frames, masks = video(tmp_path, frames=3)
    ckpt = f"checkpoint={checkpoint}"
    later = [frames, tmp_path / "missing"], [masks, tmp_path / "missing_masks"]
    with pytest.raises(DatasetError, match=r"video folder .*missing does not exist"):
        memory.main(memory_config(tmp_path, tiny_home, "build", tmp_path / "m.npz", *later, ckpt))
    with pytest.raises(ConfigError, match="video and masks pair up: got 2 videos and 1 masks"):
        memory.main(memory_config(tmp_path, tiny_home, "build", tmp_path / "m.npz", [frames, frames], masks, ckpt))
    (masks / "00002.png").unlink()
    with pytest.raises(DatasetError, match="1 of 3 frames have no mask PNG"):
        memory.main(memory_config(tmp_path, tiny_home, "build", tmp_path / "m.npz", frames, masks, ckpt))
    shutil.copy(masks / "00001.png", masks / "00002.png")
    store = read_only(tmp_path / "store")
    with pytest.raises(ConfigError, match=r"memory folder .*store cannot be written"):
        memory.main(memory_config(tmp_path, tiny_home, "build", store / "m.npz", frames, masks, ckpt))
    with pytest.raises(ConfigError, match=r"memory=.*store is a folder; a memory is one file"):
        memory.main(memory_config(tmp_path, tiny_home, "build", store, frames, masks, ckpt))
    with pytest.raises(ConfigError, match=r"method must be one of .*, got 'iou'"):
        memory.main(memory_config(tmp_path, tiny_home, "build", tmp_path / "m.npz", frames, masks, ckpt, "method=iou"))
    assert not (tmp_path / "m.npz").exists() and contents(tmp_path / "run") == []


def test_build_does_not_replace_a_memory_silently(built, checkpoint, tmp_path, tiny_home, monkeypatch):
    mem, frames, masks = built
    copy = tmp_path / "objects.npz"
    shutil.copy(mem, copy)
    ckpt = f"checkpoint={checkpoint}"
    with monkeypatch.context() as guard:
        guard.setattr(Tracker, "step", lambda *a: pytest.fail("a frame was tracked before the refusal"))
        with pytest.raises(
            ConfigError, match=r"memory=.*objects\.npz exists; build does not replace a memory silently"
        ):
            memory.main(memory_config(tmp_path, tiny_home, "build", copy, frames, masks, ckpt))
    two = memory.main(
        memory_config(tmp_path, tiny_home, "build", copy, [frames, frames], [masks, masks], ckpt, "overwrite=true")
    )
    assert len(ObjectMemory.load(copy)) == len(two) == 2 * len(ObjectMemory.load(mem))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["objects.npz", "run"]


def test_a_kill_while_a_memory_is_saved_leaves_the_previous_memory_loadable(tmp_path):
    path = tmp_path / "objects.npz"
    old = ObjectMemory(4, built_with={"sha1": "a"})
    old.add(np.eye(4)[:2], [{"id": 1}, {"id": 2}])
    old.save(path)
    script = textwrap.dedent(
        f"""
        import os, signal
        import numpy as np
        from airobject_pyg.tracking.memory import ObjectMemory
        new = ObjectMemory(4, built_with={{"sha1": "b"}})
        new.add(np.eye(4), [{{"id": i}} for i in range(4)])
        os.replace = lambda *args: os.kill(os.getpid(), signal.SIGKILL)  # killed once the new file is written
        new.save({str(path)!r})
        """
    )
    assert subprocess.run([sys.executable, "-c", script]).returncode == -signal.SIGKILL
    loaded = ObjectMemory.load(path)
    assert len(loaded) == 2 and loaded.built_with == {"sha1": "a"}
    (tmp,) = leftovers(path)  # the killed writer's temporary file, which the leftover cleaner finds
    stale = time.time() - STALE_TMP_SECONDS - 60
    os.utime(tmp, (stale, stale))
    new = ObjectMemory(4, built_with={"sha1": "c"})
    new.add(np.eye(4)[:3], [{"id": i} for i in range(3)])
    new.save(path)
    assert leftovers(path) == [] and len(ObjectMemory.load(path)) == 3


def test_an_interrupted_save_keeps_the_previous_memory(tmp_path, monkeypatch):
    path = tmp_path / "objects.npz"
    old = ObjectMemory(4)
    old.add(np.eye(4)[:2], [{"id": 1}, {"id": 2}])
    old.save(path)

    def interrupted(handle, **arrays):
        handle.write(b"PK\x03\x04 half a memory")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ObjectMemory(4).save(path)
    assert len(ObjectMemory.load(path)) == 2 and leftovers(path) == []


def test_the_earlier_folder_layout_is_named(tmp_path):
    (tmp_path / "mem").mkdir()
    (tmp_path / "mem" / "entries.json").write_text("{}")
    with pytest.raises(MemoryFileError, match=r"is a folder of the earlier layout .* build it again"):
        ObjectMemory.load(tmp_path / "mem")
    (tmp_path / "x.npz").write_bytes(b"not a memory")
    with pytest.raises(MemoryFileError, match=r"not a memory file \(not an \.npz archive\)"):
        ObjectMemory.load(tmp_path / "x.npz")


def test_a_query_prints_before_it_writes_and_reads_a_memory_on_a_read_only_mount(
    built, checkpoint, tmp_path, tiny_home, read_only, monkeypatch, capsys, caplog
):
    mem, frames, masks = built
    shelf = tmp_path / "shelf"
    shelf.mkdir()
    shutil.copy(mem, shelf / "objects.npz")
    read_only(shelf)
    cfg = memory_config(tmp_path, tiny_home, "query", shelf / "objects.npz", frames, masks, f"checkpoint={checkpoint}")
    (found,) = memory.main(cfg)["videos"]
    assert len(found["objects"]) == 3 and sorted(p.name for p in shelf.iterdir()) == ["objects.npz"]
    assert json.loads((tmp_path / "run" / "query.json").read_text())["videos"] == [found]
    capsys.readouterr()

    def unwritable(path, record):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(memory, "write_json", unwritable)
    cfg = memory_config(tmp_path, tiny_home, "query", mem, frames, masks, f"checkpoint={checkpoint}", run="run2")
    with caplog.at_level(logging.ERROR), pytest.raises(OSError, match="No space left"):
        memory.main(cfg)
    printed = capsys.readouterr().out
    assert printed.count("identity ") == 3 and "#1 " in printed
    assert "the results above could not be written to" in caplog.text


def test_a_query_into_an_unwritable_run_folder_is_refused_before_work(
    built, checkpoint, tmp_path, tiny_home, read_only, no_frames
):
    mem, frames, masks = built
    read_only(tmp_path / "run")
    with pytest.raises(ConfigError, match=r"run folder \(paths\.output_dir\) .*run cannot be written"):
        memory.main(memory_config(tmp_path, tiny_home, "query", mem, frames, masks, f"checkpoint={checkpoint}"))


def test_a_query_answers_every_video_and_says_when_one_has_no_object(built, checkpoint, tmp_path, tiny_home, capsys):
    mem, frames, masks = built
    empty = tmp_path / "empty_masks"
    for png in masks.iterdir():
        labels_png(empty / png.name, np.zeros((H, W), np.uint8))
    cfg = memory_config(tmp_path, tiny_home, "query", mem, [frames, frames], [masks, empty], f"checkpoint={checkpoint}")
    result = memory.main(cfg)
    assert [len(v["objects"]) for v in result["videos"]] == [3, 0]
    assert [v["masks"] for v in result["videos"]] == [str(masks), str(empty)]
    printed = capsys.readouterr().out
    assert (
        printed.count("identity ") == 3
        and "no object with at least 3 keypoints to describe: nothing to query" in printed
    )


# --- track_eval ---------------------------------------------------------------------------------------------------


def eval_config(tmp_path, home, val, test, *overrides):
    """``track_eval`` on the DAVIS-layout folders ``val`` and ``test`` (sets named so), IoU-only and temporal."""
    sets = [
        "~val.mots",
        "~val.davis16",
        "~test.davis",
        f"+val.val={{_target_:airobject_pyg.data.davis.DavisDataset,root:'{val}'}}",
        f"+test.test={{_target_:airobject_pyg.data.davis.DavisDataset,root:'{test}'}}",
        "methods=[iou,temporal]",
        "search.rounds=1",
    ]
    return compose_config("track_eval", [*sets, *overrides], tmp_path / "run", home)


def test_track_eval_checks_annotations_and_its_folder_before_work(
    checkpoint, tmp_path, tiny_home, read_only, monkeypatch
):
    monkeypatch.setattr(track_eval, "load_model", lambda *a, **k: pytest.fail("the model was read before the refusal"))
    val = davis_layout(tmp_path / "val", videos=("a",), frames=4, objects=1)
    test = davis_layout(tmp_path / "test", videos=("c", "d"), frames=4, objects=2)
    ckpt = f"checkpoint={checkpoint}"
    for png in (test / "Annotations" / "d").iterdir():
        png.unlink()
    match = r"test\.test .*video 'd' has no annotations \(.*d holds no PNG of its frames"
    with pytest.raises(DatasetError, match=match):
        track_eval.main(eval_config(tmp_path, tiny_home, val, test, ckpt))
    (test / "Annotations" / "d").rmdir()
    with pytest.raises(DatasetError, match=r"video 'd' has no annotations \(.*d does not exist\)"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, test, ckpt))
    stage1 = checkpoint.parents[1] / "stage1" / "last.ckpt"
    with pytest.raises(CheckpointError, match="needs a stage 2"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, f"checkpoint={stage1}"))
    with pytest.raises(ConfigError, match="segments must be an integer >= 1, got 0"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpt, "segments=0"))
    with pytest.raises(ConfigError, match=r"methods must be a non-empty list of .*, got \['iou', 'nearest'\]"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpt, "methods=[iou,nearest]"))
    with pytest.raises(ConfigError, match=r"search.values.iou_gate: iou_gate must be > 0"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpt, "search.values.iou_gate=[0,0.5]"))
    with pytest.raises(ConfigError, match=r"search.values.speed: not an association setting"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpt, "+search.values.speed=[1]"))
    with pytest.raises(ConfigError, match=r"search.last: 'speed' is not an association setting"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpt, "search.last=[reid_frames,speed]"))
    with pytest.raises(ConfigError, match=r"search.last must be a list of association settings, got 'reid_frames'"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpt, "search.last=reid_frames"))
    match = r"method=crop needs crop embeddings: features with crops .* but features=sift has none"
    with pytest.raises(ConfigError, match=match):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, "features=sift", "methods=[crop]"))
    match = r"method=crop_masked needs the masked crop embeddings: features=semantic_masked"
    with pytest.raises(ConfigError, match=match):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, "features=semantic", "methods=[crop_masked]"))
    with pytest.raises(ConfigError, match=r"method=floor needs checkpoint=<a trained checkpoint> or features="):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, "~features", "methods=[floor]"))
    read_only(tmp_path / "run")
    with pytest.raises(ConfigError, match=r"run folder \(paths\.output_dir\) .*run cannot be written"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpt))


def test_track_eval_with_the_settings_of_an_earlier_run_searches_nothing_and_refuses_what_does_not_fit(
    checkpoint, tmp_path, tiny_home, monkeypatch
):
    """``chosen=<tracking.json>``: each method, and each checkpoint of one, tracks with the settings chosen there (the
    val sets may be left out); a file without a method's row, with other checkpoints, or with settings missing or out
    of range is refused before any video is read."""
    scores = {"HOTA": 50.0, "AssA": 40.0, "DetA": 60.0, "IDF1": 55.0, "identities": 3, "objects": 2}
    monkeypatch.setattr(track_eval, "evaluate_tracker", lambda *a, **k: dict(scores))
    monkeypatch.setattr(track_eval, "choose", lambda *a: pytest.fail("a setting was searched"))
    used = []
    trackers = track_eval.trackers
    monkeypatch.setattr(
        track_eval, "trackers", lambda m, method, a, k: used.append((method, a)) or trackers(m, method, a, k)
    )
    val = davis_layout(tmp_path / "val", videos=("a",), frames=4, objects=1)
    iou = dataclasses.asdict(Association(iou_gate=0.2, max_age=10))
    seeds = [dataclasses.asdict(Association(reid_threshold=t)) for t in (0.6, 0.7)]
    earlier = {
        "chosen_on": "mean HOTA over val/continuous, val/revisit",
        "methods": {
            # written before start_without_descriptor existed: it takes the value of that run, false
            "iou": {"chosen": {k: v for k, v in iou.items() if k != "start_without_descriptor"}},
            "temporal": {"seeds": [{"checkpoint": str(checkpoint), "chosen": c} for c in seeds]},
        },
    }
    path = tmp_path / "earlier.json"
    path.write_text(json.dumps(earlier))
    ckpts = f"checkpoint=[{checkpoint},{checkpoint}]"
    results = track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpts, f"chosen={path}", "~val"))
    assert used == [
        ("iou", Association(**iou)),
        ("temporal", Association(**seeds[0])),
        ("temporal", Association(**seeds[1])),
    ]
    assert results["sets"] == {"val": [], "test": ["test"]} and results["chosen_on"].endswith(f"(in {path})")
    assert [s["chosen"] for s in results["methods"]["temporal"]["seeds"]] == seeds
    assert sorted(results["methods"]["iou"]["scores"]) == ["test/continuous", "test/revisit"]

    monkeypatch.setattr(track_eval, "load_model", lambda *a, **k: pytest.fail("the model was read before the refusal"))

    def refused(match, record=None, *overrides):
        path.write_text(record if isinstance(record, str) else json.dumps(record))
        with pytest.raises(ConfigError, match=match):
            track_eval.main(
                eval_config(tmp_path, tiny_home, val, val, ckpts, f"chosen={path}", "overwrite=true", *overrides)
            )

    refused(r"chosen=.*earlier.json: not a readable tracking.json \(JSONDecodeError", '{"methods": {')
    refused(
        r"has no temporal row \(it has \['iou'\]\): drop it from methods",
        {**earlier, "methods": {"iou": {"chosen": iou}}},
    )
    one_seed = {**earlier["methods"], "temporal": {"seeds": earlier["methods"]["temporal"]["seeds"][:1]}}
    refused(r"temporal has settings for 1 checkpoints, this run has 2", {**earlier, "methods": one_seed})
    other = {**earlier["methods"], "temporal": {"seeds": [{"checkpoint": "other.ckpt", "chosen": c} for c in seeds]}}
    refused(r"temporal's settings 0 were chosen for checkpoint other.ckpt, not ", {**earlier, "methods": other})
    sha = {
        **earlier["methods"],
        "temporal": {
            "seeds": [{"checkpoint": str(checkpoint), "checkpoint_sha1": "0" * 40, "chosen": c} for c in seeds]
        },
    }
    refused(r"temporal's settings 0 were chosen for checkpoint", {**earlier, "methods": sha})
    partial = {k: v for k, v in iou.items() if k != "reid_iou_gate"}
    refused(
        r"chosen=.*, iou: the settings must be every one of .*reid_iou_gate",
        {**earlier, "methods": {**earlier["methods"], "iou": {"chosen": partial}}},
    )
    bad = {**iou, "iou_gate": 0}
    refused(
        r"chosen=.*, iou: chosen.iou_gate must be a number in \(0.0, 1.0\], got 0",
        {**earlier, "methods": {**earlier["methods"], "iou": {"chosen": bad}}},
    )
    refused(r"val must map set names to datasets", earlier, "chosen=null", "~val")


def test_a_video_whose_annotations_hold_no_object_is_named(tmp_path):
    root = davis_layout(tmp_path / "d", videos=("a", "b"), frames=3, objects=1)
    for png in (root / "Annotations" / "b").iterdir():
        labels_png(png, np.zeros((H, W), np.uint8))
    with pytest.raises(DatasetError, match=r"video 'b' of .*: no object in any of its 3 frames' annotations"):
        ground_truth(DavisDataset(root))


def test_track_eval_prints_its_table_before_it_writes_and_refuses_an_earlier_run(
    checkpoint, tmp_path, tiny_home, monkeypatch, capsys, caplog
):
    scores = {"HOTA": 50.0, "AssA": 40.0, "DetA": 60.0, "IDF1": 55.0, "identities": 3, "objects": 2}
    monkeypatch.setattr(track_eval, "evaluate_tracker", lambda *a, **k: dict(scores))
    val = davis_layout(tmp_path / "val", videos=("a",), frames=4, objects=1)
    ckpt = f"checkpoint={checkpoint}"
    track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpt))
    capsys.readouterr()
    with pytest.raises(ConfigError, match=r"holds the outputs of an earlier run \(tracking\.json\)"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpt))

    def unwritable(path, record):
        raise OSError(errno.EROFS, "Read-only file system", str(path))

    monkeypatch.setattr(track_eval, "write_json", unwritable)
    with caplog.at_level(logging.ERROR), pytest.raises(OSError, match="Read-only file system"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpt, "overwrite=true"))
    printed = capsys.readouterr().out
    assert "| iou | val | 50.0 | 40.0 | 55.0 | 3 / 2 | 50.0 | 40.0 | 55.0 | 3 / 2 |" in printed
    assert "| temporal | test | 50.0 | 40.0 | 55.0 | 3 / 2 |" in printed
    assert "the table above could not be written" in caplog.text


def test_an_interrupted_track_eval_goes_on_from_its_last_finished_row(
    checkpoint, tmp_path, tiny_home, monkeypatch, capsys
):
    """Killed during the second checkpoint of `temporal`: the rerun scores only that checkpoint, and the table is
    the one of an uninterrupted run. Other settings, or an unreadable partial file, are refused before any video."""
    scores = {"HOTA": 50.0, "AssA": 40.0, "DetA": 60.0, "IDF1": 55.0, "identities": 3, "objects": 2}
    monkeypatch.setattr(track_eval, "evaluate_tracker", lambda *a, **k: dict(scores))
    val = davis_layout(tmp_path / "val", videos=("a",), frames=4, objects=1)
    ckpts = f"checkpoint=[{checkpoint},{checkpoint}]"
    loaded = []

    def killed_at_the_second(*args, **kwargs):
        loaded.append(args[0])
        if len(loaded) == 2:
            raise KeyboardInterrupt
        return load_model(*args, **kwargs)

    monkeypatch.setattr(track_eval, "load_model", killed_at_the_second)
    with pytest.raises(KeyboardInterrupt):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpts))
    run = tmp_path / "run"
    kept = json.loads((run / track_eval.PARTIAL).read_text())
    assert not (run / "tracking.json").exists()
    assert list(kept["methods"]) == ["iou"] and [s["checkpoint"] for s in kept["seeds"]["temporal"]] == [
        str(checkpoint)
    ]

    with pytest.raises(ConfigError, match=r"interrupted run with other settings \(segments differ\)"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpts, "segments=2"))
    chosen, choose = [], track_eval.choose
    monkeypatch.setattr(track_eval, "choose", lambda *a: chosen.append(a) or choose(*a))
    monkeypatch.setattr(track_eval, "load_model", lambda *a, **k: loaded.append(a[0]) or load_model(*a, **k))
    results = track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpts))
    assert len(loaded) == 3 and len(chosen) == 1  # iou kept, the first checkpoint kept, the second scored
    assert [s["checkpoint"] for s in results["methods"]["temporal"]["seeds"]] == [str(checkpoint)] * 2
    assert json.loads((run / "tracking.json").read_text())["methods"] == json.loads(json.dumps(results["methods"]))
    assert not (run / track_eval.PARTIAL).exists()
    assert "| temporal | val | 50.0 ± 0.0 | 40.0 ± 0.0 | 55.0 ± 0.0 | 3, 3 / 2 |" in capsys.readouterr().out

    (run / "tracking.json").unlink()
    (run / track_eval.PARTIAL).write_text('{"settings": ')
    with pytest.raises(ConfigError, match=r"tracking\.partial\.json \(an interrupted run's rows\) cannot be read"):
        track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpts))
    track_eval.main(eval_config(tmp_path, tiny_home, val, val, ckpts, "overwrite=true"))  # starts over
    assert len(loaded) == 5 and not (run / track_eval.PARTIAL).exists()


# --- 5. one convention ----------------------------------------------------------------------------------------------


def test_no_entry_point_imports_another():
    package = Path(airobject_pyg.__file__).parent
    for name in ENTRY_POINTS:
        imported = set()
        for node in ast.walk(ast.parse((package / f"{name}.py").read_text())):
            if isinstance(node, ast.ImportFrom):
                base = "airobject_pyg" + (f".{node.module}" if node.module else "") if node.level else node.module
                imported |= {base} | {f"{base}.{alias.name}" for alias in node.names}
            elif isinstance(node, ast.Import):
                imported |= {alias.name for alias in node.names}
        others = {f"airobject_pyg.{other}" for other in ENTRY_POINTS if other != name}
        assert not imported & others, f"{name}.py imports the entry point(s) {sorted(imported & others)}"


@pytest.mark.parametrize("name", ["track", "memory", "track_eval"])
def test_the_tracking_commands_are_hydra_apps_with_an_overwrite_switch(name, tmp_path, tiny_home):
    cfg = compose_config(name, [], tmp_path, tiny_home)
    assert cfg.overwrite is False and "paths" in cfg
    assert hasattr(getattr(airobject_pyg, name).main, "__wrapped__")  # hydra.main


def test_track_eval_describes_with_the_masked_crops_too(tmp_path, tiny_home):
    """track_eval's default features are semantic with the masked crop (crop_masked is a row); everything else is
    features=semantic's, and features=semantic keeps the box crop alone."""
    default = compose_config("track_eval", [], tmp_path / "a", tiny_home).features
    semantic = compose_config("track_eval", ["features=semantic"], tmp_path / "b", tiny_home).features
    assert default.crops.masked is True and semantic.crops.masked is False
    default.crops.masked = False
    assert default == semantic
