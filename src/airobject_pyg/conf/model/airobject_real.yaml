# AirObject for real video (experiment=airobject_real): the paper's networks, with the TCN normalising each frame
# before the mean over frames (nn/temporal/tcn.py: node-weighted pooling lost to the 3D baseline on held-out video
# with small objects). `model=airobject` gives the paper's TCN in the same recipe.
defaults:
  - airobject
  - _self_

temporal:
  normalize_frames: true
