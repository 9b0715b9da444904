"""`python -m airobject_pyg.memory command=build|query ...`: an object memory across videos (``conf/memory.yaml``).

command=build checkpoint=C video=[DIR,...] masks=[M,...] memory=FILE [index=faiss]
    tracks each video and stores every identity's descriptor with its video, identity, frames and first/last frame
    in one file that records the checkpoint's SHA-1 and the method;
command=query checkpoint=C memory=FILE video=DIR masks=M [k=5]
    tracks each video and lists, for each of its identities, the k most similar objects of the memory: printed,
    then written to ``query.json`` in the run directory.

Everything (values, every video and its masks, the memory file or where it goes, the memory's checkpoint) is
checked before the first frame (`airobject_pyg.checks.check_memory_config`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

import airobject_pyg.config  # noqa: F401  (registers the resolvers the configs use)
from airobject_pyg.checks import check_memory_config
from airobject_pyg.io import remove_outputs
from airobject_pyg.tracking import Tracker
from airobject_pyg.tracking.factory import tracker_maker
from airobject_pyg.tracking.memory import ObjectMemory
from airobject_pyg.tracking.video_io import VideoInput, write_json

log = logging.getLogger("airobject_pyg.memory")


def describe_video(make: Callable[[], Tracker], video: VideoInput) -> tuple[np.ndarray, list[dict]]:
    """Track one video with a fresh tracker (``make()``); each identity's final descriptor and its metadata (none
    when no object had a graph).

    Shapes:
        Returns descriptors ``[identities, D]`` (``[0, 0]`` when there are none).
    """
    tracker = make()
    for path, masks in video:
        image, colour = tracker.read(path)
        tracker.step(image, masks, colour)
    objects = [o for o in tracker.objects if o.state.frames]
    if not objects:
        return np.zeros((0, 0), np.float32), []
    desc = tracker.describer.describe([o.state for o in objects]).cpu().numpy()
    meta = [
        {
            "video": str(video.video),
            "id": o.id,
            "frames": len(o.frames),
            "first_seen": o.frames[0],
            "last_seen": o.frames[-1],
        }
        for o in objects
    ]
    return desc, meta


def build(cfg: DictConfig, videos: list[VideoInput], built_with: dict) -> ObjectMemory:
    make, memory = tracker_maker(cfg), None
    for video in videos:
        desc, meta = describe_video(make, video)
        if not meta:
            log.warning("%s: no object with enough keypoints to describe", video.video)
            continue
        memory = memory or ObjectMemory(desc.shape[1], cfg.index, built_with)
        memory.add(desc, meta)
        log.info("%s: %d objects added", video.video, len(meta))
    if memory is None:
        raise SystemExit(f"build: no object was described in any of the {len(videos)} videos; nothing was written")
    memory.save(cfg.memory)
    log.info("memory %s: %d objects", cfg.memory, len(memory))
    return memory


def query(cfg: DictConfig, videos: list[VideoInput], memory: ObjectMemory) -> dict:
    make = tracker_maker(cfg)
    result: dict = {"memory": str(cfg.memory), "checkpoint": str(cfg.checkpoint), "k": cfg.k, "videos": []}
    for video in videos:
        desc, meta = describe_video(make, video)
        scores, keys = memory.query(desc, cfg.k) if meta else (np.zeros((0, 0)), np.zeros((0, 0), int))
        objects = [
            {**m, "matches": [{**memory.entries[int(k)], "score": float(s)} for s, k in zip(srow, krow)]}
            for m, srow, krow in zip(meta, scores, keys)
        ]
        result["videos"].append({"video": str(video.video), "masks": str(video.masks), "objects": objects})
        print(f"{video.video}:")
        if not objects:
            print(f"  no object with at least {cfg.min_keypoints} keypoints to describe: nothing to query")
        for obj in objects:
            best = ", ".join(f"{m['video']}#{m['id']} {m['score']:.3f}" for m in obj["matches"])
            print(f"  identity {obj['id']} ({obj['frames']} frames): {best}")
    path = Path(cfg.paths.output_dir) / "query.json"
    try:
        write_json(path, result)
    except OSError as error:
        log.error("the results above could not be written to %s: %s: %s", path, type(error).__name__, error)
        raise
    log.info("wrote %s", path)
    return result


@hydra.main(config_path="conf", config_name="memory", version_base="1.3")
def main(cfg: DictConfig) -> ObjectMemory | dict:
    checked = check_memory_config(cfg)  # every value, video and the memory, before a frame is tracked
    if cfg.print_config:
        log.info("config:\n%s", OmegaConf.to_yaml(cfg))
    if cfg.command == "build":
        return build(cfg, checked.videos, checked.built_with)
    remove_outputs(checked.earlier)
    return query(cfg, checked.videos, checked.memory)


if __name__ == "__main__":
    main()
