# @package _global_
# AirObject trained for real video: semantic keypoints (features=semantic: SIFT keypoints described by an ImageNet
# CNN's feature maps and their own SIFT descriptor, with each object's crop embedding), a frame model that starts at
# its floor (model=airobject_semantic: before training it is the floor of both inputs, the mean of the keypoint
# descriptors beside the crop embedding, and every stage keeps its start when no epoch beats it on validation),
# stages 1 and 2 on real labelled video mixed with optical-flow pseudo-tracks, random views of COCO instances and
# the built-in data (data=real_mix), cross-video negatives in training and evaluation, batches from several videos,
# the TCN started from the trained 2D head. No stage 0: on this backend pre-training on views never beat its start
# (README, Real video); the views of half the COCO images are part of stage 1's data instead.
# The baselines trained the same way: `experiment=airobject_real model=seqnet stage1.monitor=frame` (NetVLAD in
# stage 1, chosen by its own score: it has no mean; SeqNet in stage 2). The SIFT recipe's README numbers are of
# commit b8c6e6b's form of this experiment (with stage 0).
defaults:
  - override /data: real_mix
  - override /features: semantic
  - override /model: airobject_semantic
eval:
  negatives: cross_video
datamodule:
  # Several videos per batch: single-object videos get negatives, BatchNorm sees mixed statistics.
  videos_per_batch: 4
stage1:
  # One epoch: 684 batches with the COCO views, 19 min with a second run beside it on 2 CPU cores (about 12 min at
  # the rate measured alone), plus 2.5 min a validation pass (README, Real video).
  max_epochs: 1
  # Stage 1 keeps its start (the floor) when no epoch beats it on validation, judged by the 3D baseline: what the
  # TCN starts from. Judged by the 2D baseline it kept the start over an epoch that lifted the 3D baseline on
  # validation from 57.4 to 66.8 and 70.3 (seeds 0, 1) while the 2D score fell from 44.4 to 43.8 and 43.6.
  start_as_candidate: true
  monitor: mean
  module:
    train_negatives: cross_video
stage2:
  # Training epochs from the cached stage-1 features take seconds; each validation pass re-runs the frame model
  # (about 3 min with a second run beside it).
  max_epochs: 6
  init_from_frame_head: true
  start_as_candidate: true
  module:
    train_negatives: cross_video
    cached_features: true
