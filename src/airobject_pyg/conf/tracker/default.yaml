# @package _global_
# The tracker's model and association settings, shared by `track` and `memory` (airobject_pyg.tracking.factory).

# A stage-2 checkpoint (stage 1 for method=single_frame / mean_of_frames; none for the untrained methods, which
# then take features=<a conf/features choice>, and for method=iou).
checkpoint: null
# The descriptor: temporal (streaming AirObject), single_frame (each frame's 2D descriptor), mean_of_frames (the
# 3D baseline), floor (the mean of the object's keypoint descriptors, untrained), crop / crop_masked (the mean of
# the object's box-crop / masked-crop embeddings from an ImageNet CNN, untrained; features with crops, e.g.
# features=semantic, and for crop_masked features=semantic_masked), or iou (mask IoU alone: the classic
# baseline, no model; not for the memory).
method: temporal
# Frames kept per object for temporal encoders that cannot stream exactly (all but the TCN); >= 1.
window: 16
# Objects with fewer keypoints have no graph (they continue a track by overlap alone, and start one only with
# association.start_without_descriptor); >= 1.
min_keypoints: 3
# cpu, or cuda / cuda:<n> where a GPU is present.
device: cpu
# bf16 autocast for the frame model (CPUs with AMX, GPUs); the object states stay float32.
bf16: false
# The association (airobject_pyg.tracking.tracker: the tracks seen last frame by a fused, gated score of overlap
# and cosine; then lost tracks and the memory by descriptor alone; then new tracks). The values are those
# track_eval chose for method=temporal, the default, on mots_0005 and the DAVIS-2016 validation videos (seed 2 of
# the real recipe, in the search with blind_iou_gate; README, Tracking, has every method's: give another method's
# as association.* overrides).
association:
  _target_: airobject_pyg.tracking.Association
  # Overlap with a track's predicted mask (mask: its last mask moved by its Kalman filter) or box (box).
  overlap: mask
  # Step 1 (tracks seen last frame): a pair is a candidate where overlap >= iou_gate (in (0, 1]) and
  # cosine >= cosine_gate (in [-1, 1]); score = iou_weight * overlap + (1 - iou_weight) * cosine.
  iou_gate: 0.5
  cosine_gate: -1.0
  iou_weight: 0.25
  # Step 2 (re-identification, descriptor alone; method=iou: overlap with the last mask >= reid_iou_gate): a pair
  # is a candidate where cosine >= reid_threshold, in [-1, 1].
  reid_threshold: 0.5
  # Step 2, last part: the tracks still left (seen last frame, lost, in the memory near the mask) against their
  # last masks (boxes) by the score of step 1, a candidate where overlap >= reid_iou_gate (in (0, 1]; null:
  # iou_gate): an object that was away, or whose mask changed more than step 1's gate allows.
  reid_iou_gate: null
  # Steps 1 and 2: the overlap gate of a pair that no cosine checks (the mask or the track has no descriptor: a
  # small or textureless object), in (0, 1]; null: the step's gate (iou_gate, reid_iou_gate).
  blind_iou_gate: 0.2
  # Frames a lost track keeps its motion model and its priority before it goes to the memory; >= 0.
  max_age: 30
  # Consecutive frames a new track needs to get an identity (its masks are 0 until then); >= 1.
  min_hits: 1
  # Frames a new identity keeps being compared, by its descriptor as it grows, with the identities not seen since it
  # appeared (lost and in the memory), taken in by one that reaches reid_threshold; >= 0 (0: only its first frame,
  # in step 2).
  reid_frames: 0
  # A mask without a descriptor (fewer than min_keypoints keypoints) and without a track starts one (true),
  # followed by its overlap until its masks are described, or stays untracked, id 0 (false).
  start_without_descriptor: false
