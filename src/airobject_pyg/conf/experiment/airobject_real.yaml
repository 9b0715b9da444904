# @package _global_
# AirObject trained for real video: semantic keypoints (features=semantic: SIFT keypoints described by an ImageNet
# CNN's feature maps and their own SIFT descriptor, with each object's crop embedding), a frame model that starts at
# its floor (model=airobject_semantic: before training it is the floor of both inputs, the mean of the keypoint
# descriptors beside the crop embedding, and every stage keeps its start when no epoch beats it on validation),
# stage 0 self-supervised pre-training on random views of real images (pretrain=coco_davis), stages 1 and 2 on real
# labelled video mixed with optical-flow pseudo-tracks and the built-in data (data=real_mix), cross-video negatives in
# training and evaluation, batches from several videos, the TCN started from the trained 2D head.
# The baselines trained the same way: `experiment=airobject_real model=seqnet` (NetVLAD in stages 0-1, SeqNet in
# stage 2). The earlier SIFT recipe: `experiment=airobject_real features=sift model=airobject_real`.
defaults:
  - override /data: real_mix
  - override /pretrain: coco_davis
  - override /features: semantic
  - override /model: airobject_semantic
pretrain:
  # One epoch already lifts the 2D baseline from the floor's 60.9 to 70.9 on the validation videos (SIFT, README).
  max_epochs: 2
eval:
  negatives: cross_video
datamodule:
  # Several videos per batch: single-object videos get negatives, BatchNorm sees mixed statistics.
  videos_per_batch: 4
stage1:
  max_epochs: 3
  # Stages 0 and 1 keep their start (the floor; stage 0's result) when no epoch beats it on validation.
  start_as_candidate: true
  module:
    train_negatives: cross_video
stage2:
  # Cheap from the cached stage-1 features: train long.
  max_epochs: 10
  init_from_frame_head: true
  start_as_candidate: true
  module:
    train_negatives: cross_video
    cached_features: true
