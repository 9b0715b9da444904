# ORB keypoints + TEBLID-256 binary descriptors unpacked to +-1 floats (the paper's D_p = 256).
# Needs opencv-contrib-python-headless (pip install 'airobject_pyg[contrib]', replacing opencv-python-headless).
defaults:
  # features/crops=lite2 adds the crop embeddings (and the crop floors to every result).
  - crops: none
  - _self_
name: orb_teblid
dim: 256
backend:
  _target_: airobject_pyg.features.ORBTeblid
  # ORB's nfeatures: the strongest keypoints per frame.
  max_keypoints: 2048
  # TEBLID's sampling-window scale; 1.0 is the value for ORB keypoints.
  scale_factor: 1.0
  # ORB pyramid.
  orb_scale_factor: 1.2
  n_levels: 8
  fast_threshold: 20
