"""A frame model that starts at its floor: before training the 2D descriptor is the frame's floor, the 3D baseline
the mean of those, the TCN started from the head the same (or the sequence floor, node-weighted); with crops, the
floor of both inputs side by side. The fused inference copy computes the same function, gate open or not."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch_geometric.data import Data

from airobject_pyg.inference import mean_descriptor
from airobject_pyg.nn.encoder import FloorResidual, GraphEncoder
from airobject_pyg.nn.frame_models import AirCode
from airobject_pyg.nn.heads import FrameHead
from airobject_pyg.nn.temporal import TCN, MeanOfFrames
from airobject_pyg.sequence import collate, frame_to_sequence, make_sequence

D_P, D_CROP, D_O = 6, 5, 16


def graph(num_nodes: int, seed: int, crop: bool = False) -> Data:
    g = torch.Generator().manual_seed(seed)
    pos = torch.rand(num_nodes, 2, generator=g) * 2 - 1
    src = torch.arange(num_nodes - 1)
    edge_index = torch.cat([torch.stack([src, src + 1]), torch.stack([src + 1, src])], dim=1)
    data = Data(x=torch.rand(num_nodes, D_P, generator=g) * 3, pos=pos, edge_index=edge_index)
    if crop:
        data.crop = torch.randn(1, D_CROP, generator=g)
    return data


def batch_of(crop: bool = False):
    sequences = [
        make_sequence([graph(4, 0, crop), graph(7, 1, crop), graph(3, 2, crop)], obj=0, video=0),
        make_sequence([graph(5, 3, crop), graph(9, 4, crop)], obj=1, video=0),
    ]
    return collate(sequences)


def model(d_crop: int = 0) -> AirCode:
    encoder = GraphEncoder(D_P, d_m=4, d_o=D_O, hidden=8, floor_residual=True, d_crop=d_crop)
    return AirCode(encoder, FrameHead(D_O, init="identity")).eval()


def padded(rows: torch.Tensor, start: int = 0) -> torch.Tensor:
    out = torch.zeros(len(rows), D_O)
    out[:, start : start + rows.shape[1]] = rows
    return out


def frame_floor(batch) -> torch.Tensor:
    """Slow reference: per frame, the mean of its nodes' unit descriptors, L2."""
    rows = []
    for f in range(int(batch.num_frames.sum())):
        rows.append(F.normalize(F.normalize(batch.x[batch.frame == f], dim=1).mean(0), dim=0))
    return torch.stack(rows)


def test_the_untrained_frame_model_is_the_floor():
    batch = batch_of()
    frame_model = model()
    assert frame_model.starts_at_floor and not AirCode(GraphEncoder(D_P, d_o=D_O), FrameHead(D_O)).starts_at_floor
    with torch.no_grad():
        out = frame_model(batch)
    torch.testing.assert_close(out.descriptors, padded(frame_floor(batch)))
    # the 3D baseline is the mean of those; the node-weighted TCN from the head is the sequence floor itself
    three_d = MeanOfFrames(D_O)(out.nodes, batch, out.descriptors)
    expected = F.normalize(
        torch.stack([frame_floor(batch)[frame_to_sequence(batch) == b].mean(0) for b in (0, 1)]), dim=1
    )
    torch.testing.assert_close(three_d, padded(expected))
    node_weighted = TCN(D_O)
    assert node_weighted.init_from_head(frame_model.head)
    torch.testing.assert_close(node_weighted(out.nodes, batch), padded(mean_descriptor(batch)))
    per_frame = TCN(D_O, normalize_frames=True)
    assert per_frame.init_from_head(frame_model.head)
    torch.testing.assert_close(per_frame(out.nodes, batch), three_d)


def test_with_crops_the_start_is_both_inputs_side_by_side():
    batch = batch_of(crop=True)
    with torch.no_grad():
        out = model(D_CROP)(batch)
    crops = F.normalize(batch.crop, dim=1)
    means = torch.stack([F.normalize(batch.x[batch.frame == f], dim=1).mean(0) for f in range(len(crops))])
    torch.testing.assert_close(out.descriptors, F.normalize(padded(means) + padded(crops, D_P), dim=1))


def test_a_batch_without_the_crops_the_model_takes_is_refused():
    with pytest.raises(ValueError, match="the batch has no `crop`.*features/crops=lite2"):
        model(D_CROP)(batch_of(crop=False))


def test_training_opens_the_gate_and_reset_restores_the_start():
    batch = batch_of(crop=True)
    frame_model = model(D_CROP).train()
    optimiser = torch.optim.Adam(frame_model.parameters(), lr=1e-2)
    for _ in range(3):
        loss = -frame_model(batch).descriptors[:, 0].sum()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    floor = frame_model.encoder.floor
    assert floor.gate.item() != 0.0  # the GAT branch's gate gets a gradient at once
    assert frame_model.encoder.layers[0].merge.weight.grad.abs().sum() > 0  # and once open, the branch does
    frame_model.encoder.reset_parameters()
    assert floor.gate.item() == 0.0
    torch.testing.assert_close(floor.projection.weight, torch.eye(D_O, D_P))


def test_the_inference_copy_is_the_same_function():
    batch = batch_of(crop=True)
    frame_model = model(D_CROP)
    with torch.no_grad():
        frame_model.encoder.floor.gate.fill_(0.7)
        frame_model.encoder.floor.projection.weight.add_(0.1 * torch.randn(D_O, D_P))
        expected = frame_model(batch)
        fast = frame_model.for_inference()(batch)
    torch.testing.assert_close(fast.descriptors, expected.descriptors, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(fast.nodes.x_s, expected.nodes.x_s, rtol=1e-4, atol=1e-5)


def test_widths_that_cannot_hold_the_floor_are_refused():
    with pytest.raises(ValueError, match="needs d_o >= d_p \\+ d_crop; got d_o=8, d_p=6, d_crop=5"):
        FloorResidual(6, 8, 5)
    with pytest.raises(ValueError, match="d_crop=5: the crop embedding enters through floor_residual"):
        GraphEncoder(D_P, d_o=D_O, d_crop=5)
