# AirObject's graph attention encoder (paper 3.3) with the paper's dimensions.
# The graph layer is the `conv` subgroup (gat | gatv2 | transformer); any torch_geometric MessagePassing plugs in
# with `model.encoder.conv._target_=theirpkg.MyConv` (it is called as conv(in_channels=..., out_channels=...)).
defaults:
  - conv: gat

_target_: airobject_pyg.nn.encoder.GraphEncoder
d_p: ${features.dim}
d_m: 16
d_o: 2048
hidden: 512
num_layers: 2
# L2-normalise keypoint descriptors first (a no-op for SuperPoint; SIFT's have norms near 512).
normalize_descriptors: true
# Start at the floor: a residual path passes each node's unit descriptor into x_s, the GAT branch gated from 0
# (nn/encoder.py, FloorResidual; model=airobject_semantic). d_crop: the crop embedding's width when it enters that
# path as a graph-level input (0: not used; needs features with crops).
floor_residual: false
d_crop: 0
