"""`python -m airobject_pyg.track checkpoint=<ckpt> video=<frames dir> masks=<masks>`: identities across a video.

Writes into the run directory ``ids/<stem>.png`` (pixel value = identity: a DAVIS palette PNG, or 16-bit where a
frame holds an identity above 254), ``tracks.txt`` (the same in the MOTS txt format, which TrackEval's
MOTSChallenge scripts score), ``tracks.json`` (per identity: frames, boxes, assignment scores, first and last
seen; written last) and ``tracks.mp4`` (the frames with coloured masks and ids). Everything is checked before the
first frame (`airobject_pyg.checks.check_track_config`); a run that fails or is interrupted removes what it wrote.
"""

from __future__ import annotations

import contextlib
import logging
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

import airobject_pyg.config  # noqa: F401  (registers the resolvers the configs use)
from airobject_pyg.checks import TRACK_OUTPUTS, check_track_config
from airobject_pyg.data.images import read_image
from airobject_pyg.io import remove_outputs
from airobject_pyg.tracking.factory import make_tracker
from airobject_pyg.tracking.video_io import AnnotatedVideo, frame_number, mots_lines, write_ids, write_json, write_text

log = logging.getLogger(__name__)


@hydra.main(config_path="conf", config_name="track", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    checked = check_track_config(cfg)  # every value and input, before the model is read or a frame tracked
    if cfg.print_config:
        log.info("config:\n%s", OmegaConf.to_yaml(cfg))
    (video,) = checked.videos
    tracker = make_tracker(cfg)
    out = Path(cfg.paths.output_dir)
    if checked.earlier:
        log.info("overwrite=true: removing the earlier run's %s", ", ".join(p.name for p in checked.earlier))
        remove_outputs(checked.earlier)
    start = time.perf_counter()
    try:
        with contextlib.ExitStack() as stack:
            annotated = None
            if cfg.video_out:
                annotated = stack.enter_context(AnnotatedVideo(out / "tracks.mp4", video.size, cfg.fps))
            bar = tqdm(video, total=len(video), unit="frame")
            lines = []
            for t, (path, masks) in enumerate(bar):
                image, colour = tracker.read(path)  # decoded as the training features were (grey: not converted)
                ids = tracker.step(image, masks, colour)
                labels = write_ids(out / "ids" / f"{path.stem}.png", masks, ids, video.size)
                lines += mots_lines(frame_number(path, t), labels, cfg.mots_class)
                if annotated is not None:
                    annotated.add(colour if colour is not None else read_image(path, color=True), masks, ids)
                bar.set_postfix(identities=tracker.stats.identities)
            write_text(out / "tracks.txt", lines)
        seconds = time.perf_counter() - start
        record = {
            "method": cfg.method,
            "checkpoint": cfg.checkpoint,
            "video": str(cfg.video),
            "objects": tracker.summary(),
        }
        write_json(out / "tracks.json", record)
    except BaseException:
        remove_outputs([out / name for name in TRACK_OUTPUTS])
        log.error("track stopped after %d of %d frames; its outputs were removed", tracker.stats.frames, len(video))
        raise
    log.info(
        "%d frames in %.1f s (%.1f frames/s): %d identities (%d re-identifications), %d object-frames untracked "
        "(too few keypoints), %d of tentative tracks; %s",
        len(video),
        seconds,
        len(video) / max(seconds, 1e-9),
        tracker.stats.identities,
        tracker.stats.reidentified,
        tracker.stats.untracked,
        tracker.stats.tentative,
        out,
    )
    return record


if __name__ == "__main__":
    main()
