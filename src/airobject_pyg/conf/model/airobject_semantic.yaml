# AirObject that starts at its floor (experiment=airobject_real): the real recipe's networks (frame-normalised TCN)
# with the encoder's residual path from its input (nn/encoder.py, FloorResidual) and an identity 2D head, so that
# before training the 2D descriptor is the frame's floor, the 3D baseline the mean of those, and the TCN started from
# the head the same; training adds to it (stage1.start_as_candidate keeps the start when no epoch beats it).
# The crop embedding enters the residual path as a graph-level input (features=semantic carries it).
defaults:
  - airobject_real
  - _self_

encoder:
  floor_residual: true
  d_crop: 1280
frame_model:
  head:
    init: identity
