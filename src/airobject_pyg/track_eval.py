"""`python -m airobject_pyg.track_eval checkpoint=<ckpt> val=<DAVIS root> val_split=<file> test=<DAVIS root>`

Compares association methods with TrackEval on real video (`airobject_pyg.tracking.evaluation`): mask IoU only,
the untrained floor (mean of the object's keypoint descriptors), single-frame AirObject descriptors, the 3D
baseline, streaming temporal AirObject, and temporal + IoU gating. Each method's threshold (and the gate's weight)
is chosen on the validation videos (revisit protocol, best HOTA); the test videos are then scored once per
protocol. Prints a markdown table, then writes ``tracking.json`` into the run directory. Everything is checked
before a video is read (`airobject_pyg.checks.check_track_eval_config`); ``conf/track_eval.yaml`` has the options.
"""

from __future__ import annotations

import functools
import itertools
import logging
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from airobject_pyg.checks import check_track_eval_config
from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.io import remove_outputs
from airobject_pyg.tracking import Tracker
from airobject_pyg.tracking.evaluation import ObservationCache, davis_frames, evaluate_tracker, protocol_sequences
from airobject_pyg.tracking.factory import load_model
from airobject_pyg.tracking.video_io import write_json

log = logging.getLogger("airobject_pyg.track_eval")

# method name -> (tracker method, iou weights to try); thresholds are tried for each.
METHODS = {
    "iou": ("iou", [0.0]),
    "floor": ("floor", [0.0]),
    "single_frame": ("single_frame", [0.0]),
    "mean_of_frames": ("mean_of_frames", [0.0]),
    "temporal": ("temporal", [0.0]),
    "temporal+iou": ("temporal", [0.25, 0.5]),
}
THRESHOLDS = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]


@hydra.main(config_path="conf", config_name="track_eval", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    checked = check_track_eval_config(cfg)  # every value, video and annotation folder, before any video is read
    if cfg.print_config:
        log.info("config:\n%s", OmegaConf.to_yaml(cfg))
    model = load_model(cfg.checkpoint, device=cfg.device, bf16=cfg.bf16)
    describer, backend, builder = model.describer, model.backend, model.builder
    cache = ObservationCache(Tracker(describer, backend, builder))  # frame-model outputs, shared by every run

    val_videos = davis_frames(DavisDataset(cfg.val, videos=cfg.val_split))
    test_videos = davis_frames(DavisDataset(cfg.test))
    remove_outputs(checked.earlier)
    val = protocol_sequences(val_videos, "revisit", cfg.segments)
    results: dict = {"checkpoint": cfg.checkpoint, "val": sorted(val_videos), "test": sorted(test_videos)}
    for name, (method, weights) in METHODS.items():
        start = time.perf_counter()
        makers = {
            (threshold, weight): functools.partial(
                Tracker, describer, backend, builder, method=method, threshold=threshold, iou_weight=weight
            )
            for threshold, weight in itertools.product(THRESHOLDS, weights)
        }
        scored = {key: evaluate_tracker(make, val, cache) for key, make in makers.items()}
        best = max(scored, key=lambda key: scored[key]["HOTA"])
        row = {"chosen_on_val": {"threshold": best[0], "iou_weight": best[1]}, "val_revisit": scored[best]}
        for protocol in ("continuous", "revisit"):
            sequences = protocol_sequences(test_videos, protocol, cfg.segments)
            row[f"test_{protocol}"] = evaluate_tracker(makers[best], sequences, cache)
        results[name] = row
        log.info("%s: %s (%.0f s)", name, row, time.perf_counter() - start)
    print(table(results))
    path = Path(cfg.paths.output_dir) / "tracking.json"
    try:
        write_json(path, results)
    except OSError as error:
        log.error("the table above could not be written to %s: %s: %s", path, type(error).__name__, error)
        raise
    log.info("wrote %s", path)
    return results


def table(results: dict) -> str:
    """The comparison as a markdown table."""
    lines = [
        "| method | threshold / IoU weight (val) | val revisit HOTA | test continuous HOTA / AssA / IDF1 "
        "| test revisit HOTA / AssA / IDF1 | identities (test revisit / objects) |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for name in METHODS:
        r = results[name]
        c, v = r["test_continuous"], r["test_revisit"]
        lines.append(
            f"| {name} | {r['chosen_on_val']['threshold']} / {r['chosen_on_val']['iou_weight']} "
            f"| {r['val_revisit']['HOTA']:.1f} | {c['HOTA']:.1f} / {c['AssA']:.1f} / {c['IDF1']:.1f} "
            f"| {v['HOTA']:.1f} / {v['AssA']:.1f} / {v['IDF1']:.1f} | {v['identities']} / {v['objects']} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
