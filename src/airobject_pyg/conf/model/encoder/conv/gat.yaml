# PyG GATConv with the public code's settings (airobject_pyg.nn.encoder.GAT_DEFAULTS: 4 concatenated heads,
# LeakyReLU slope 0.2, self-loops). Override any of them, e.g. model.encoder.conv.heads=8.
_target_: torch_geometric.nn.GATConv
_partial_: true
heads: ${gat_default:heads}
concat: ${gat_default:concat}
negative_slope: ${gat_default:negative_slope}
add_self_loops: ${gat_default:add_self_loops}
