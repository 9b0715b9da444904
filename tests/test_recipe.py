"""The real-data recipe's parts: mixed-video batches and training negatives, the TCN started from the 2D head, the
untrained floor, RootSIFT, the cache key of a union of datasets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch_geometric.data import Data

from airobject_pyg.data.tracks import VideoBatchSampler
from airobject_pyg.features import SIFT, FeatureCache, settings_key
from airobject_pyg.inference import FLOOR_NAME, Describer, mean_descriptor
from airobject_pyg.lightning.modules import negative_groups
from airobject_pyg.nn.heads import FrameHead
from airobject_pyg.nn.losses import matching_loss
from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal import TCN, AttentionTCN, MeanOfFrames
from airobject_pyg.sequence import collate, make_sequence


def test_one_video_per_batch_is_the_original_sampler():
    videos = [0] * 10 + [1] * 7 + [2] * 1
    sampler = VideoBatchSampler(videos, batch_size=4, seed=3)
    for batch in sampler:
        assert len({videos[i] for i in batch}) == 1 and len(batch) >= 2
    assert sorted(i for b in sampler for i in b) == list(range(17))  # video 2's single sample gives no batch


def test_mixed_batches_draw_equal_chunks_from_several_videos():
    videos = [v for v in range(6) for _ in range(8)]
    sampler = VideoBatchSampler(videos, batch_size=8, seed=0, videos_per_batch=4)
    batches = list(sampler)
    assert sorted(i for b in batches for i in b) == list(range(48))
    assert all(len(b) == 8 for b in batches)
    assert np.mean([len({videos[i] for i in b}) for b in batches]) > 2.5
    assert list(VideoBatchSampler(videos, 8, seed=0, videos_per_batch=4)) == batches  # deterministic by seed
    assert list(sampler) != batches  # a new epoch, a new order
    with pytest.raises(ValueError, match="videos_per_batch"):
        VideoBatchSampler(videos, 8, videos_per_batch=9)


def test_within_video_negatives_stay_available_and_single_object_videos_get_cross_video_ones():
    # Two single-object videos (DAVIS-2016): two frames each of objects 0 and 1, far apart.
    desc = torch.tensor([[1.0, 0.0], [1.0, 0.1], [0.9, 0.3], [0.95, 0.2]])
    labels, video = torch.tensor([0, 0, 1, 1]), torch.tensor([0, 0, 1, 1])
    kwargs = {"margin": 0.2, "reduction": "sum", "hardest_negative": False}
    within = matching_loss(desc, labels, groups=negative_groups("within_video", video), **kwargs)
    cross = matching_loss(desc, labels, groups=negative_groups("cross_video", video), **kwargs)
    positives = matching_loss(desc, labels, groups=torch.arange(4), **kwargs)  # no negative anywhere
    assert within == pytest.approx(float(positives))  # no object shares a video with another: no negative term
    assert cross > within + 1.0  # the other video's object is now a (hard) negative
    # With two objects in one video, within-video keeps exactly that video's pair.
    two = matching_loss(
        desc, labels, groups=negative_groups("within_video", torch.zeros(4, dtype=torch.long)), **kwargs
    )
    assert two == pytest.approx(float(cross))
    with pytest.raises(ValueError, match="train_negatives"):
        negative_groups("everything", video)


def _batch(seed: int = 0, d_p: int = 8):
    g = torch.Generator().manual_seed(seed)
    sequences = []
    for obj, frames in enumerate([3, 2, 4]):
        graphs = []
        for _ in range(frames):
            n = int(torch.randint(3, 9, (1,), generator=g))
            graphs.append(
                Data(
                    x=torch.randn(n, d_p, generator=g) * 5,
                    pos=torch.rand(n, 2),
                    edge_index=torch.zeros(2, 0, dtype=torch.long),
                )
            )
        sequences.append(make_sequence(graphs, obj=obj, video=0))
    return collate(sequences)


def _batch_with_features(d_o: int = 16):
    """A batch of 3 sequences, random node features for it, and an untrained 2D head of that width."""
    batch = _batch()
    x_s = torch.rand(batch.num_nodes, d_o)
    return batch, NodeFeatures(x_s=x_s, x_l=torch.rand(batch.num_nodes, d_o)), FrameHead(d_o)


def test_a_tcn_started_from_the_head_is_the_head_on_the_mean_of_all_nodes():
    batch, feats, head = _batch_with_features()
    d_o, x_s = feats.x_s.size(1), feats.x_s
    tcn = TCN(d_o)
    assert tcn.init_from_head(head)
    means = torch.stack([x_s[batch.batch == b].mean(0) for b in range(batch.num_graphs)])
    expected = F.normalize(means @ head.lin.weight.T, dim=1)
    torch.testing.assert_close(tcn(feats, batch), expected)
    attention = AttentionTCN(d_o, heads=2, attn_dim=8)
    assert attention.init_from_head(head)
    torch.testing.assert_close(attention.tcn.conv.weight[:, :, 0], head.lin.weight)
    assert not MeanOfFrames(d_o).init_from_head(head)
    with pytest.raises(ValueError, match="init_from_head"):
        TCN(8).init_from_head(head)


def test_a_frame_normalised_tcn_started_from_the_head_is_the_3d_baseline():
    batch, feats, head = _batch_with_features()
    d_o, x_s = feats.x_s.size(1), feats.x_s
    torch.nn.init.normal_(head.lin.bias, std=0.5)  # a bias that matters: the 3D baseline keeps it
    tcn = TCN(d_o, normalize_frames=True)
    assert tcn.init_from_head(head)
    frame_descriptors = head(x_s, batch)
    expected = MeanOfFrames(d_o)(feats, batch, frame_descriptors)
    torch.testing.assert_close(tcn(feats, batch), expected)
    # Every frame weighs the same: scaling one frame's node features leaves its unit descriptor, and the output, as
    # they were only when the bias is zero; the node-weighted TCN moves towards that frame either way.
    torch.nn.init.zeros_(tcn.conv.bias)
    scaled = x_s.clone()
    scaled[batch.frame == 0] *= 10
    scaled_feats = NodeFeatures(x_s=scaled, x_l=feats.x_l)
    torch.testing.assert_close(tcn(scaled_feats, batch), tcn(feats, batch))
    node_weighted = TCN(d_o)
    node_weighted.init_from_head(head)
    assert not torch.allclose(node_weighted(scaled_feats, batch), node_weighted(feats, batch))


def test_the_floor_is_the_mean_of_normalised_keypoint_descriptors():
    batch = _batch()
    floor = mean_descriptor(batch)
    for b in range(batch.num_graphs):
        x = batch.x[batch.batch == b]
        expected = F.normalize((x / x.norm(dim=1, keepdim=True)).mean(0), dim=0)
        torch.testing.assert_close(floor[b], expected)
    assert Describer(torch.nn.Identity(), "x").floor_name == FLOOR_NAME


def test_rootsift_is_the_square_root_of_l1_normalised_sift_with_its_own_cache_key():
    rng = np.random.default_rng(0)
    image = (rng.random((120, 160)) * 255).astype(np.uint8)
    plain_kp, plain = SIFT(max_keypoints=200)(image)
    root_kp, root = SIFT(max_keypoints=200, root_sift=True)(image)
    np.testing.assert_array_equal(plain_kp, root_kp)
    np.testing.assert_allclose(root, np.sqrt(plain / plain.sum(1, keepdims=True)), rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(root, axis=1), 1.0, atol=1e-5)
    assert settings_key(SIFT(root_sift=True)) != settings_key(SIFT())
    assert "root_sift" not in SIFT().settings()  # plain SIFT keeps the cache key it always had


def test_a_union_of_datasets_is_cached_by_all_its_roots(tmp_path):
    class Part:
        def __init__(self, root):
            self.root = Path(root)

    class Union:
        def __init__(self, *roots):
            self.parts = [Part(r) for r in roots]
            self.root = self.parts[0].root

    backend = SIFT()
    one = FeatureCache.for_dataset(tmp_path, backend, "mix", Union(tmp_path / "a", tmp_path / "b"))
    other = FeatureCache.for_dataset(tmp_path, backend, "mix", Union(tmp_path / "a", tmp_path / "c"))
    alone = FeatureCache.for_dataset(tmp_path, backend, "mix", Part(tmp_path / "a"))
    assert len({one.directory, other.directory, alone.directory}) == 3
    assert FeatureCache.for_dataset(tmp_path, backend, "mix", Union(tmp_path / "a")).directory == alone.directory
