# @package _global_
# The tracker's model and association settings, shared by `track` and `memory` (airobject_pyg.tracking.factory).

# A stage-2 checkpoint (stage 1 for method=single_frame / mean_of_frames / floor; none for method=iou).
checkpoint: null
# temporal (streaming AirObject), single_frame (the 2D descriptor of each frame), mean_of_frames (3D baseline),
# floor (the mean of the object's keypoint descriptors, untrained), iou (mask IoU with each object's last mask:
# the classic baseline, no model; not for the memory).
method: temporal
# Smallest assignment score that continues an identity, in [-1, 1] (scores mix cosines and IoUs); below it a new
# identity starts. The defaults (0.4 with iou_weight 0.5) are what track_eval chose on the DAVIS-2016 validation
# videos (README, Tracking).
threshold: 0.4
# Gating, in [0, 1]: score = (1 - iou_weight) * cosine + iou_weight * mask IoU with the object's last mask.
iou_weight: 0.5
# Frames kept per object for temporal encoders that cannot stream exactly (all but the TCN); >= 1.
window: 16
# Objects with fewer keypoints have no graph (matched by IoU only when iou_weight > 0); >= 1.
min_keypoints: 3
# cpu, or cuda / cuda:<n> where a GPU is present.
device: cpu
# bf16 autocast for the frame model (CPUs with AMX, GPUs); the object states stay float32.
bf16: false
