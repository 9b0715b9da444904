"""`python -m airobject_pyg.memory build|query ...`: an object memory across videos.

build --checkpoint C --video DIR --masks M [--video DIR --masks M ...] --out MEMORY [--index faiss]
    tracks each video (`airobject_pyg.track`) and stores every identity's descriptor with its video, identity,
    frames and first/last frame;
query --memory MEMORY --checkpoint C --video DIR --masks M [--k 5]
    tracks a video and lists, for each of its identities, the k most similar objects of the memory
    (``query.json`` beside the memory unless ``--out``).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from airobject_pyg.data.images import read_image
from airobject_pyg.tracking import Tracker
from airobject_pyg.tracking.factory import make_tracker
from airobject_pyg.tracking.memory import ObjectMemory
from airobject_pyg.tracking.video_io import frame_files, read_masks, write_json

log = logging.getLogger("airobject_pyg.memory")


def track_video(args: argparse.Namespace, video: str, masks: str) -> Tracker:
    """Run the tracker of the checkpoint over one video."""
    cfg = OmegaConf.create(
        {
            "checkpoint": args.checkpoint,
            "method": "temporal",
            "threshold": args.threshold,
            "iou_weight": args.iou_weight,
            "window": 16,
            "min_keypoints": 3,
            "device": "cpu",
            "bf16": False,
        }
    )
    tracker = make_tracker(cfg)
    frames = frame_files(video)
    for path, frame_masks in zip(frames, read_masks(masks, frames, Path(video).name)):
        tracker.step(read_image(path), frame_masks)
    return tracker


def descriptors_of(tracker: Tracker) -> tuple[np.ndarray, list[dict]]:
    """Each identity's current descriptor and its metadata."""
    objects = [o for o in tracker.objects if o.state.frames]
    if not objects:
        return np.zeros((0, 0), np.float32), []
    desc = tracker.describer.describe([o.state for o in objects]).cpu().numpy()
    meta = [
        {"id": o.id, "frames": len(o.frames), "first_seen": o.frames[0], "last_seen": o.frames[-1]} for o in objects
    ]
    return desc, meta


def build(args: argparse.Namespace) -> ObjectMemory:
    if len(args.video) != len(args.masks):
        raise SystemExit("build: give one --masks per --video")
    memory = None
    for video, masks in zip(args.video, args.masks):
        desc, meta = descriptors_of(track_video(args, video, masks))
        if not meta:
            log.warning("%s: no object with enough keypoints to describe", video)
            continue
        memory = memory or ObjectMemory(desc.shape[1], args.index)
        memory.add(desc, [m | {"video": str(video)} for m in meta])
        log.info("%s: %d objects added", video, len(meta))
    if memory is None:
        raise SystemExit("build: no object was described in any video")
    memory.save(args.out)
    log.info("memory %s: %d objects", args.out, len(memory))
    return memory


def query(args: argparse.Namespace) -> dict:
    memory = ObjectMemory.load(args.memory, args.index)
    desc, meta = descriptors_of(track_video(args, args.video[0], args.masks[0]))
    scores, keys = memory.query(desc, args.k) if meta else (np.zeros((0, 0)), np.zeros((0, 0), int))
    result = {
        "video": str(args.video[0]),
        "objects": [
            {**m, "matches": [{**memory.entries[int(k)], "score": float(s)} for s, k in zip(srow, krow)]}
            for m, srow, krow in zip(meta, scores, keys)
        ],
    }
    write_json(Path(args.out or args.memory) / "query.json", result)
    for obj in result["objects"]:
        best = ", ".join(f"{m['video']}#{m['id']} {m['score']:.3f}" for m in obj["matches"])
        print(f"identity {obj['id']} ({obj['frames']} frames): {best}")
    return result


def main(argv: list[str] | None = None) -> object:
    parser = argparse.ArgumentParser(prog="python -m airobject_pyg.memory", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("build", "query"):
        p = sub.add_parser(name)
        p.add_argument("--checkpoint", required=True)
        p.add_argument("--video", action="append", required=True)
        p.add_argument("--masks", action="append", required=True)
        p.add_argument("--index", choices=["exact", "faiss"], default="exact")
        p.add_argument("--threshold", type=float, default=0.4)
        p.add_argument("--iou-weight", type=float, default=0.5)
        p.add_argument("--out", default=None)
    sub.choices["build"].set_defaults(func=build)
    sub.choices["query"].add_argument("--memory", required=True)
    sub.choices["query"].add_argument("--k", type=int, default=5)
    sub.choices["query"].set_defaults(func=query)
    args = parser.parse_args(argv)
    if args.command == "build" and not args.out:
        parser.error("build needs --out <memory folder>")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    return args.func(args)


if __name__ == "__main__":
    main()
