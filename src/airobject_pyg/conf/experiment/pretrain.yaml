# @package _global_
# What self-supervised pre-training alone gives: stage 0 on random views of real images (pretrain=coco_davis),
# no further training (stage1.max_epochs=0), the 2D baseline and the untrained floor on the 10 DAVIS-2016
# validation videos with cross-video negatives.
defaults:
  - override /data: davis2016_split
  - override /pretrain: coco_davis
eval:
  negatives: cross_video
stage1:
  max_epochs: 0
model:
  temporal: null
  mean_name: 3d_baseline
