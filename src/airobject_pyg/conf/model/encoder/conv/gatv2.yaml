# PyG GATv2Conv (dynamic attention, Brody et al. 2022) in place of GATConv, with the same settings
# (airobject_pyg.nn.encoder.GAT_DEFAULTS).
_target_: torch_geometric.nn.GATv2Conv
_partial_: true
heads: ${gat_default:heads}
concat: ${gat_default:concat}
negative_slope: ${gat_default:negative_slope}
add_self_loops: ${gat_default:add_self_loops}
