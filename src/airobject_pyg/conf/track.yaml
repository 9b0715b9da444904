# python -m airobject_pyg.track checkpoint=<stage-2 ckpt> video=<frames dir> masks=<masks> [method=...]
# Global tracking: per-frame class-agnostic instance masks (ids ignored) in; per-frame id PNGs, tracks.json and an
# annotated mp4 out, in the run directory. Every value and input is checked before the first frame
# (airobject_pyg.checks.check_track_config).
defaults:
  - _self_
  - tracker: default
  - paths: default

# The video's frames: a folder of .jpg images (DAVIS layout: JPEGImages/<video>), played in natural name order.
video: ???
# The instance masks: a folder of PNGs, an .npz [T, K, H, W] or a YouTube-VIS .json (airobject_pyg.tracking.video_io).
masks: ???
# A frame without a mask file: error (refused before work), or empty (tracked as a frame with no objects; counted).
missing_masks: error
# Write the annotated mp4 (true or false), at fps frames per second (> 0).
video_out: true
fps: 10
# A run directory that holds an earlier run's outputs (ids/, tracks.json, tracks.mp4) is refused; true removes them.
overwrite: false
print_config: false

hydra:
  run:
    dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
