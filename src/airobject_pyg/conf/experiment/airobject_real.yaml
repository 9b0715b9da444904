# @package _global_
# AirObject trained for real video: stage 0 self-supervised pre-training on random views of real images
# (pretrain=coco_davis), stage 1 and 2 on real labelled video mixed with optical-flow pseudo-tracks and the
# built-in data (data=real_mix), cross-video negatives in training and evaluation, batches from several videos,
# the TCN started from the trained 2D head. Validated and reported on the 10 DAVIS-2016 validation videos.
# The baselines trained the same way: `experiment=airobject_real model=seqnet` (NetVLAD in stages 0-1, SeqNet in
# stage 2).
defaults:
  - override /data: real_mix
  - override /pretrain: coco_davis
  - override /model: airobject_real
pretrain:
  # One epoch already lifts the 2D baseline from the floor's 60.9 to 70.9 on the validation videos (README).
  max_epochs: 2
eval:
  negatives: cross_video
datamodule:
  # Several videos per batch: single-object videos get negatives, BatchNorm sees mixed statistics.
  videos_per_batch: 4
stage1:
  max_epochs: 3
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
