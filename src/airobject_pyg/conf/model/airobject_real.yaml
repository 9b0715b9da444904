# AirObject for real video (experiment=airobject_real): the paper's networks, with the TCN normalising each frame
# before the mean over frames (temporal=tcn_frames, nn/temporal/tcn.py: node-weighted pooling lost to the 3D baseline
# on held-out video with small objects). `model=airobject` gives the paper's TCN in the same recipe; any other
# temporal encoder replaces it with `model/temporal=<name>`.
defaults:
  - airobject
  - override temporal: tcn_frames
  - _self_
