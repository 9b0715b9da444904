# GATConv computed densely per complete graph (airobject_pyg.nn.complete_gat.CompleteGATConv): the same function and
# parameters as `gat`, without GATConv's [E, heads, C] message tensor, which complete graphs of real objects cannot
# hold (graph=complete; a Delaunay graph goes through GATConv unchanged).
defaults:
  - gat
  - _self_

_target_: airobject_pyg.nn.complete_gat.CompleteGATConv
