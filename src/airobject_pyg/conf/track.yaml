# python -m airobject_pyg.track checkpoint=<stage-2 ckpt> video=<frames dir> masks=<masks> [method=...]
# Global tracking: per-frame class-agnostic instance masks (ids ignored) in; per-frame id PNGs, tracks.json and an
# annotated mp4 out, in the run directory. Every value and input is checked before the first frame
# (airobject_pyg.checks.check_track_config).
defaults:
  - _self_
  - tracker: default
  # Without a checkpoint, the untrained methods (floor, crop, crop_masked) read these (e.g. features=semantic);
  # with one, a choice here replaces the checkpoint's (the features after a width check).
  - features: null
  - graph: null
  - paths: default

# The video's frames: a folder of .jpg images (DAVIS layout: JPEGImages/<video>), played in natural name order.
video: ???
# The instance masks: a folder of PNGs (DAVIS palette or binary, MOTS 16-bit), an .npz [T, K, H, W], a YouTube-VIS
# .json, a MOTS txt (frame id class h w rle) or a MOTChallenge det.txt / gt.txt of boxes (airobject_pyg.tracking.video_io).
masks: ???
# A frame without a mask file: error (refused before work), or empty (tracked as a frame with no objects; counted).
missing_masks: error
# The MOTS txt of the run (tracks.txt: frame id class height width rle, what TrackEval's MOTSChallenge scripts
# read), its objects of class mots_class (2: pedestrian).
mots_class: 2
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
