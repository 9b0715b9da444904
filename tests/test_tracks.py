"""Object tracks, the authors' window sampler and the video-grouped batch sampler."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from airobject_pyg.data.tracks import (
    ObjectTrack,
    SampleDataset,
    VideoBatchSampler,
    build_tracks,
    frame_samples,
    sequence_samples,
    windows,
)
from airobject_pyg.features import ObjectPoints
from airobject_pyg.graphs import ObjectGraphBuilder


def test_windows_known_answers():
    assert windows(10, 4) == [[0, 1, 2, 3], [4, 5, 6, 7]]  # the trailing 2 frames are dropped
    assert windows(10, 4, stride=2) == [[0, 1, 2, 3], [2, 3, 4, 5], [4, 5, 6, 7], [6, 7, 8, 9]]
    assert windows(10, 3, dilation=1) == [[0, 2, 4], [6, 8, 10]][:1]
    assert windows(12, 3, dilation=1) == [[0, 2, 4], [6, 8, 10]]
    assert windows(10, 2, start=3, end=8) == [[3, 4], [5, 6]]
    assert windows(3, 4) == []


@pytest.mark.parametrize("kwargs", [{"seq_len": 0}, {"seq_len": 2, "dilation": -1}, {"seq_len": 2, "stride": 0}])
def test_windows_bad_arguments(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs.keys() - {"seq_len"}), "seq_len")):
        windows(10, **kwargs)


def _points(n, rng, d=8):
    kp = rng.uniform(10, 50, (n, 2)).astype(np.float32)
    return ObjectPoints(kp, rng.normal(size=(n, d)).astype(np.float32), (10, 10, 50, 50))


def test_build_tracks_skips_and_counts():
    rng = np.random.default_rng(0)
    video_a = SimpleNamespace(
        name="a",
        frames=[
            {1: _points(5, rng), 2: _points(0, rng)},
            {1: _points(2, rng), 2: _points(4, rng)},
            {1: _points(6, rng)},
        ],
    )
    video_b = SimpleNamespace(name="b", frames=[{7: _points(3, rng)}, {7: _points(9, rng)}])
    tracks, stats = build_tracks([video_a, video_b], ObjectGraphBuilder())
    assert [(t.video, t.object_id, t.frames) for t in tracks] == [(0, 1, [0, 2]), (0, 2, [1]), (1, 7, [0, 1])]
    assert [t.obj for t in tracks] == [0, 1, 2]
    assert (stats.object_frames, stats.empty, stats.too_few, stats.objects) == (7, 1, 1, 3)
    assert [g.num_nodes for g in tracks[0].graphs] == [5, 6]
    seq = tracks[2].sequence([0, 1])
    assert seq.num_frames == 2 and seq.frame.tolist() == [0] * 3 + [1] * 9
    assert seq.obj.item() == 2 and seq.video.item() == 1


def _track(video, obj, n):
    return ObjectTrack(video, f"v{video}", obj, obj, list(range(n)), [None] * n)


def test_samples_and_short_tracks():
    tracks = [_track(0, 0, 9), _track(0, 1, 2)]
    assert len(frame_samples(tracks)) == 11
    seqs = sequence_samples(tracks, seq_len=4)
    assert [s.positions for s in seqs] == [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1)]


def test_sample_dataset_builds_sequences():
    rng = np.random.default_rng(1)
    video = SimpleNamespace(name="a", frames=[{1: _points(4 + t, rng)} for t in range(5)])
    tracks, _ = build_tracks([video], ObjectGraphBuilder())
    ds = SampleDataset(tracks, sequence_samples(tracks, seq_len=2))
    assert len(ds) == 2
    assert ds[1].num_frames == 2 and ds[1].num_nodes == 6 + 7


def test_video_batch_sampler_groups_videos_and_covers_samples():
    videos = [0] * 37 + [1] * 5 + [2] * 1
    sampler = VideoBatchSampler(videos, batch_size=16, seed=3)
    batches = list(sampler)
    assert len(batches) == len(sampler)
    for b in batches:
        assert len({videos[i] for i in b}) == 1
        assert len(b) >= 2
    seen = sorted(i for b in batches for i in b)
    assert seen == list(range(42))  # the lone sample of video 2 cannot form a pair
    assert sorted(len(b) for b in batches) == [5, 5, 16, 16]
    assert list(sampler) != batches  # a new order every epoch
    assert [sorted(b) for b in VideoBatchSampler(videos, 16, seed=3)] == [sorted(b) for b in batches]


def test_video_batch_sampler_merges_a_lone_tail():
    batches = list(VideoBatchSampler([0] * 33, batch_size=16))
    assert sorted(len(b) for b in batches) == [16, 17]


def test_video_batch_sampler_rejects_batch_of_one():
    with pytest.raises(ValueError, match="batch_size"):
        VideoBatchSampler([0, 0], batch_size=1)


def test_sequence_batch_from_dataset_collates():
    from airobject_pyg.sequence import collate

    rng = np.random.default_rng(2)
    video = SimpleNamespace(name="a", frames=[{1: _points(5, rng), 2: _points(6, rng)} for _ in range(4)])
    tracks, _ = build_tracks([video], ObjectGraphBuilder())
    ds = SampleDataset(tracks, sequence_samples(tracks, seq_len=2))
    batch = collate([ds[i] for i in range(len(ds))])
    assert batch.num_graphs == 4
    assert torch.equal(batch.obj, torch.tensor([0, 0, 1, 1]))
    assert int(batch.frame.max()) == 7
