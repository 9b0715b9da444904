# AirObject that starts at its floor (experiment=airobject_real): the real recipe's networks (frame-normalised TCN)
# with the encoder's residual path from its input (nn/encoder.py, FloorResidual) and an identity 2D head, so that
# before training the 2D descriptor is the frame's floor, the 3D baseline the mean of those, and the TCN started from
# the head the same; training adds to it (stage1.start_as_candidate keeps the start when no epoch beats it).
# d_crop: the width of the object's crop embedding entering the residual path as a graph-level input
# (features=semantic carries it; efficientnet-lite2's is 1280), 0: not an input. Validation chose 0 over 1280, three
# seeds each (README, Real video, "Without the crop input": cross-video 87.15 +- 0.43 against 73.45 +- 0.87); the
# earlier recipe is model.encoder.d_crop=1280. The crop floor is still scored beside it (features carry the crops).
defaults:
  - airobject_real
  - _self_

encoder:
  floor_residual: true
  d_crop: 0
frame_model:
  head:
    init: identity
