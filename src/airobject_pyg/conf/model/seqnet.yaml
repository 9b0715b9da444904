# The SeqNet baseline: NetVLAD frame descriptors (stage 1), then SeqNet over each sequence of them (stage 2,
# temporal filter 1 so that any sequence length works, 4096 dims), NetVLAD frozen.
defaults:
  - baseline@frame_model.netvlad: netvlad
  - _self_

name: seqnet
frame_name: netvlad
mean_name: null

frame_model:
  _target_: airobject_pyg.nn.frame_models.NetVLADFrames

temporal:
  _target_: airobject_pyg.nn.temporal.FrameSeqNet
  d_p: ${features.dim}
  num_clusters: ${model.frame_model.netvlad.num_clusters}
  out_dim: 4096
  kernel: 1
