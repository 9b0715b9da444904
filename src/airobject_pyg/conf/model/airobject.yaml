# AirObject: graph attention encoder + 2D head (stage 1), a temporal encoder over its node features (stage 2).
defaults:
  - encoder: default
  - temporal: tcn
  - _self_

# Results names: the stage-2 method, the stage-1 single-frame method, the mean of stage-1 descriptors.
name: airobject
frame_name: 2d_baseline
mean_name: 3d_baseline

frame_model:
  _target_: airobject_pyg.nn.frame_models.AirCode
  encoder: ${model.encoder}
  head:
    _target_: airobject_pyg.nn.heads.FrameHead
    d_o: ${model.encoder.d_o}
    # identity: the head passes the pooled x_s unchanged at the start (with encoder.floor_residual: the floor).
    init: default
