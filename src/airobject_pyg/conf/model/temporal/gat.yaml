# Table 5 ablation: a graph attention layer over each node's k nearest (in x_l) nodes of the other frames plus its
# frame's edges, residual, then the TCN pool. `conv` is any MessagePassing factory conv(in, out); `width: null` keeps
# the layer at full width D_o, an integer puts it in a Linear bottleneck of that width, whose output map starts at
# zero (the untrained encoder is then its TCN pool, where the pooled encoders start).
_target_: airobject_pyg.nn.temporal.TemporalGAT
d_o: ${model.encoder.d_o}
k: 4
width: null
conv:
  _target_: torch_geometric.nn.GATConv
  _partial_: true
  heads: 1
