# OpenCV SIFT, the default backend: 128-D float descriptors, no weights, works offline.
defaults:
  # features/crops=lite2 adds the crop embeddings (and the crop floors to every result).
  - crops: none
  - _self_
name: sift
# Descriptor dimension D_p (the model's input width follows it).
dim: 128
backend:
  _target_: airobject_pyg.features.SIFT
  # The strongest keypoints per frame (by response), over the whole frame; null for no limit.
  max_keypoints: 2048
  n_octave_layers: 3
  contrast_threshold: 0.04
  edge_threshold: 10.0
  sigma: 1.6
