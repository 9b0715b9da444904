# SuperPoint (MagicLeap superpoint_v1.pth layout), our implementation, with weights you provide:
# features.weights=/path/to/superpoint_v1.pth (from github.com/magicleap/SuperPointPretrainedNetwork,
# non-commercial licence). Nothing is downloaded.
defaults:
  # features/crops=lite2 adds the crop embeddings (and the crop floors to every result).
  - crops: none
  - _self_
name: superpoint
dim: 256
# Required: path of the weights file.
weights: ???
backend:
  _target_: airobject_pyg.features.SuperPoint
  weights: ${..weights}
  nms_radius: 4
  keypoint_threshold: 0.005
  # The highest-scoring keypoints per frame; null for no limit.
  max_keypoints: 2048
  remove_borders: 4
  device: cpu
