# python -m airobject_pyg.track checkpoint=<stage-2 ckpt> video=<frames dir> masks=<masks> [method=...]
# Global tracking: per-frame class-agnostic instance masks (ids ignored) in; per-frame id PNGs (DAVIS palette),
# tracks.json and an annotated mp4 out, in the run directory.
defaults:
  - _self_
  - paths: default

# A stage-2 checkpoint (stage 1 for method=single_frame / mean_of_frames; none for method=iou).
checkpoint: null
# The video's frames: a folder of .jpg images (DAVIS layout: JPEGImages/<video>).
video: ???
# The instance masks: a folder of PNGs, an .npz [T, K, H, W] or a YouTube-VIS .json (airobject_pyg.tracking.video_io).
masks: ???
# temporal (streaming AirObject), single_frame (the 2D descriptor of each frame), mean_of_frames (3D baseline),
# floor (the mean of the object's keypoint descriptors, untrained), iou (mask IoU with each object's last mask:
# the classic baseline, no model).
method: temporal
# Smallest assignment score that continues an identity; below it a new identity starts. The defaults (0.4 with
# iou_weight 0.5) are what track_eval chose on the DAVIS-2016 validation videos (README, Tracking).
threshold: 0.4
# Gating: score = (1 - iou_weight) * cosine + iou_weight * mask IoU with the object's last mask.
iou_weight: 0.5
# Frames kept per object for temporal encoders that cannot stream exactly (all but the TCN).
window: 16
min_keypoints: 3
# Write the annotated mp4 (frames per second of the video).
video_out: true
fps: 10
device: cpu
# bf16 autocast for the frame model (CPUs with AMX, GPUs); the object states stay float32.
bf16: false
print_config: false

hydra:
  run:
    dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
