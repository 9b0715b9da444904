"""`python -m airobject_pyg.track checkpoint=<ckpt> video=<frames dir> masks=<masks>`: identities across a video.

Writes into the run directory ``ids/<stem>.png`` (DAVIS palette, index = identity), ``tracks.json`` (per identity:
frames, boxes, assignment scores, first and last seen) and ``tracks.mp4`` (the frames with coloured masks and ids).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig
from tqdm.auto import tqdm

from airobject_pyg.data.images import read_image
from airobject_pyg.tracking.factory import make_tracker
from airobject_pyg.tracking.video_io import AnnotatedVideo, frame_files, read_masks, write_ids, write_json

log = logging.getLogger(__name__)


@hydra.main(config_path="conf", config_name="track", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    tracker = make_tracker(cfg)
    out = Path(cfg.paths.output_dir)
    frames = frame_files(cfg.video)
    first = read_image(frames[0], color=True)
    video = AnnotatedVideo(out / "tracks.mp4", first.shape[:2], cfg.fps) if cfg.video_out else None
    start = time.perf_counter()
    bar = tqdm(zip(frames, read_masks(cfg.masks, frames, Path(cfg.video).name)), total=len(frames), unit="frame")
    for path, masks in bar:
        grey = read_image(path)  # decoded to grey as the training features were (not converted from colour)
        ids = tracker.step(grey, masks)
        write_ids(out / "ids" / f"{path.stem}.png", masks, ids, grey.shape)
        if video is not None:
            video.add(read_image(path, color=True), masks, ids)
        bar.set_postfix(identities=tracker.stats.identities)
    if video is not None:
        video.close()
    seconds = time.perf_counter() - start
    record = {"method": cfg.method, "checkpoint": cfg.checkpoint, "video": str(cfg.video), "objects": tracker.summary()}
    write_json(out / "tracks.json", record)
    log.info(
        "%d frames in %.1f s (%.1f frames/s): %d identities, %d object-frames untracked (too few keypoints); %s",
        len(frames),
        seconds,
        len(frames) / max(seconds, 1e-9),
        tracker.stats.identities,
        tracker.stats.untracked,
        out,
    )
    return record


if __name__ == "__main__":
    main()
