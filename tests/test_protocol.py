"""The evaluation path that produces every reported number (`evaluation_items` -> batches -> `Describer` ->
`Descriptors.score`) against a plain numpy re-implementation of the protocol (loops over videos, objects,
thresholds), and the protocol's pieces on known answers."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader
from torch_geometric.data import Data
from torch_geometric.utils import scatter

import airobject_pyg.eval.protocol as protocol_module
from airobject_pyg.data.tracks import ObjectTrack
from airobject_pyg.eval.metrics import pr_counts, pr_summary
from airobject_pyg.eval.protocol import (
    QUERY,
    REFERENCE,
    chunk,
    descriptor_counts,
    evaluate_descriptors,
    evaluate_scores,
    evaluation_positions,
    pair_masks,
    score_counts,
    split_halves,
)
from airobject_pyg.inference import FLOOR_NAME, Describer
from airobject_pyg.lightning.datamodule import evaluation_items
from airobject_pyg.nn.frame_models import FrameOutput
from airobject_pyg.sequence import collate, total_frames

DIM = 6


def make_dataset(seed: int):
    """Videos -> objects -> per-frame descriptors ``[n, DIM]`` (only valid frames), some degenerate cases included.

    Object ids repeat across videos (object 1 of video "a" is not object 1 of video 7), one video has one object,
    several objects have fewer than 4 frames, one video has no object with enough frames.
    """
    rng = np.random.default_rng(seed)
    layout = {"a": [0, 9, 5, 2], 7: [11], "c": [4, 3, 6, 13, 1], "d": [3, 2], 12: [8, 8, 7]}
    data = {}
    for video, lengths in layout.items():
        data[video] = {}
        for obj, length in enumerate(lengths, start=1):
            base = rng.normal(size=DIM)
            frames = base + 0.9 * rng.normal(size=(length, DIM))
            data[video][obj] = frames / np.linalg.norm(frames, axis=1, keepdims=True)  # unit, as descriptors are
    return data


def reference_protocol(data, seq_len, negatives, thresholds):
    """The protocol as docs/METHOD.md 3 words it, written independently: one descriptor = normalised mean of frames."""

    def describe(frames):
        mean = frames.mean(axis=0)
        return mean / np.linalg.norm(mean)

    items = []  # (video, obj, side, descriptor)
    for video, objects in data.items():
        for obj, frames in objects.items():
            n = len(frames)
            split = n // 2
            if split < 2:
                continue
            for side, half in (("q", frames[:split]), ("r", frames[split:])):
                if seq_len is None:
                    items.append((video, obj, side, describe(half)))
                else:
                    start = 0
                    while start < len(half):
                        items.append((video, obj, side, describe(half[start : start + seq_len])))
                        start += seq_len
    queries = [i for i in items if i[2] == "q"]
    refs = [i for i in items if i[2] == "r"]
    curve = []
    total = {"tp": [], "matches": [], "gt": 0}
    for rho in thresholds:
        tp = matches = gt = 0
        for qv, qo, _, qd in queries:
            for rv, ro, _, rd in refs:
                if negatives == "within_video" and qv != rv:
                    continue
                same = qv == rv and qo == ro
                score = np.round(float(np.dot(qd, rd)), 4)
                if score > rho:
                    matches += 1
                    tp += int(same)
                gt += int(same)
        total["tp"].append(tp)
        total["matches"].append(matches)
        total["gt"] = gt
        precision = tp / matches if matches > 0 else 1.0
        recall = tp / gt
        curve.append((precision, recall))
    area = 0.0
    for (p0, r0), (p1, r1) in zip(curve[:-1], curve[1:]):
        area += (r0 - r1) * (p0 + p1) / 2
    return total, area, curve


class MeanOfNodes(nn.Module):
    """A stand-in frame model: a frame's descriptor is the unit mean of its nodes' rows (here one node per frame:
    the frame's own descriptor)."""

    def forward(self, batch) -> FrameOutput:
        mean = scatter(batch.x, batch.frame, dim=0, dim_size=total_frames(batch), reduce="mean")
        return FrameOutput(F.normalize(mean, dim=1), None)


def tracks_of(data) -> list[ObjectTrack]:
    """The data as the pipeline's object tracks: one single-node graph per valid frame, x = the frame's row."""
    tracks = []
    for v, objects in enumerate(data.values()):
        for object_id, frames in objects.items():
            graphs = [
                Data(x=torch.from_numpy(row[None]).float(), pos=torch.zeros(1, 2), edge_index=torch.zeros(2, 0).long())
                for row in frames
            ]
            tracks.append(ObjectTrack(v, str(v), len(tracks), object_id, list(range(len(frames))), graphs))
    return tracks


def pipeline_results(data, seq_len, negatives, batch_size: int = 7) -> dict:
    """Every method's summary as `airobject_pyg.pipeline.evaluate` computes it, on the data's descriptors."""
    loader = DataLoader(evaluation_items(tracks_of(data), seq_len), batch_size=batch_size, collate_fn=collate)
    describer = Describer(MeanOfNodes(), "frames", mean_name=None, floor_name="floor")
    return {name: d.score(negatives) for name, d in describer.run(loader).items()}


def check_against_reference(summary: dict, data, seq_len, negatives) -> None:
    thresholds = torch.arange(51, dtype=torch.float64) / 50
    ref_counts, ref_area, ref_curve = reference_protocol(data, seq_len, negatives, thresholds.tolist())
    assert summary["pr_auc"] == pytest.approx(ref_area, abs=1e-12)
    assert summary["curve"]["precision"] == pytest.approx([p for p, _ in ref_curve])
    assert summary["curve"]["recall"] == pytest.approx([r for _, r in ref_curve])


@pytest.mark.parametrize("negatives", ["within_video", "cross_video"])
@pytest.mark.parametrize("seq_len", [None, 1, 2, 4])
def test_pipeline_evaluation_matches_numpy_reference(negatives, seq_len):
    """Videos with one object, objects with fewer than 4 valid frames, a video with none, thresholds that match
    nothing: the sequence items at ``seq_len`` (the floor's mean) and the single-frame method (every frame an
    item) alike."""
    data = make_dataset(seed=0)
    results = pipeline_results(data, seq_len, negatives)
    check_against_reference(results["floor"], data, seq_len, negatives)
    check_against_reference(results["frames"], data, 1, negatives)
    assert results["floor"]["curve"]["precision"][-1] == 1.0  # the top threshold matches nothing: 1 by rule


def test_protocol_counts_match_numpy_reference():
    data = make_dataset(seed=0)
    thresholds = torch.arange(51, dtype=torch.float64) / 50
    for negatives in ("within_video", "cross_video"):
        ref_counts, _, _ = reference_protocol(data, None, negatives, thresholds.tolist())
        loader = DataLoader(evaluation_items(tracks_of(data)), batch_size=64, collate_fn=collate)
        d = Describer(MeanOfNodes(), "frames", mean_name=None).run(loader)[FLOOR_NAME]
        q, r = d.side == QUERY, d.side == REFERENCE
        counts = descriptor_counts(d.desc[q], d.obj[q], d.video[q], d.desc[r], d.obj[r], d.video[r], negatives)
        assert counts.tp.tolist() == ref_counts["tp"] and counts.matches.tolist() == ref_counts["matches"]
        assert int(counts.gt) == ref_counts["gt"]


def test_batch_size_does_not_change_the_numbers():
    data = make_dataset(seed=1)
    one = pipeline_results(data, 2, "cross_video", batch_size=1)
    many = pipeline_results(data, 2, "cross_video", batch_size=1000)
    assert {k: v["pr_auc"] for k, v in one.items()} == pytest.approx({k: v["pr_auc"] for k, v in many.items()})


def test_items_skip_short_objects_and_split_odd_lengths():
    data = make_dataset(seed=0)
    tracks = tracks_of(data)
    items = evaluation_items(tracks)
    kept = {int(i.obj) for i in items}
    assert kept == {tr.obj for tr in tracks if len(tr.frames) >= 4}
    assert [int(i.side) for i in items[:2]] == [QUERY, REFERENCE]
    assert evaluation_positions(5) == [(QUERY, [0, 1]), (REFERENCE, [2, 3, 4])]
    assert evaluation_positions(5, 1) == [
        (QUERY, [0]),
        (QUERY, [1]),
        (REFERENCE, [2]),
        (REFERENCE, [3]),
        (REFERENCE, [4]),
    ]
    assert evaluation_positions(3) == [] and evaluation_positions(0, 2) == []
    five = next(tr for tr in tracks if len(tr.frames) == 5)
    halves = [i for i in items if int(i.obj) == five.obj]
    assert [int(i.num_frames) for i in halves] == [2, 3]


def test_split_halves_and_chunk_known_answers():
    assert split_halves([]) is None
    assert split_halves([0, 1, 2]) is None
    assert split_halves([0, 1, 2, 3]) == ([0, 1], [2, 3])
    assert split_halves([0, 1, 2, 3, 4]) == ([0, 1], [2, 3, 4])
    assert split_halves(range(9)) == ([0, 1, 2, 3], [4, 5, 6, 7, 8])
    assert chunk(list(range(7)), 3) == [[0, 1, 2], [3, 4, 5], [6]]
    assert chunk(list(range(7)), None) == [list(range(7))]
    assert chunk(list(range(3)), 16) == [[0, 1, 2]]
    assert chunk([], 2) == []
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match="seq_len"):
            chunk([1, 2], bad)


def test_within_video_blocks_equal_the_masked_full_matrix():
    gen = torch.Generator().manual_seed(1)
    q, r = torch.randn(40, 5, generator=gen), torch.randn(33, 5, generator=gen)
    qo, ro = torch.randint(0, 4, (40,), generator=gen), torch.randint(0, 4, (33,), generator=gen)
    qv, rv = torch.randint(0, 5, (40,), generator=gen), torch.randint(0, 5, (33,), generator=gen)
    within = descriptor_counts(q, qo, qv, r, ro, rv, "within_video")
    cross = descriptor_counts(q, qo, qv, r, ro, rv, "cross_video")
    scores = torch.nn.functional.normalize(q, dim=1) @ torch.nn.functional.normalize(r, dim=1).T
    same_video = qv[:, None] == rv[None]
    positive = (qo[:, None] == ro[None]) & same_video
    for got, want in ((within, pr_counts(scores, positive, same_video)), (cross, pr_counts(scores, positive))):
        assert torch.equal(got.tp, want.tp) and torch.equal(got.matches, want.matches) and got.gt == want.gt
    assert within.gt == cross.gt  # positives never cross videos
    assert (cross.matches >= within.matches).all()


def test_row_blocks_give_the_same_counts(monkeypatch):
    gen = torch.Generator().manual_seed(2)
    q, r = torch.randn(50, 4, generator=gen), torch.randn(20, 4, generator=gen)
    labels = (torch.randint(0, 3, (50,), generator=gen), torch.randint(0, 2, (50,), generator=gen))
    ref_labels = (torch.randint(0, 3, (20,), generator=gen), torch.randint(0, 2, (20,), generator=gen))
    whole = [descriptor_counts(q, *labels, r, *ref_labels, mode) for mode in ("within_video", "cross_video")]
    monkeypatch.setattr(protocol_module, "_BLOCK_ELEMENTS", 45)  # 2 rows of 20 at a time
    blocked = [descriptor_counts(q, *labels, r, *ref_labels, mode) for mode in ("within_video", "cross_video")]
    for a, b in zip(whole, blocked):
        assert torch.equal(a.tp, b.tp) and torch.equal(a.matches, b.matches) and a.gt == b.gt


def _descriptors(data, seq_len):
    loader = DataLoader(evaluation_items(tracks_of(data), seq_len), batch_size=64, collate_fn=collate)
    d = Describer(MeanOfNodes(), "frames", mean_name=None).run(loader)[FLOOR_NAME]
    q, r = d.side == QUERY, d.side == REFERENCE
    return (d.desc[q], d.obj[q], d.video[q]), (d.desc[r], d.obj[r], d.video[r])


def test_pairwise_scores_equal_descriptor_scores_and_ignore_other_videos():
    (qd, qo, qv), (rd, ro, rv) = _descriptors(make_dataset(seed=3), 1)
    scores = F.normalize(qd, dim=1) @ F.normalize(rd, dim=1).T
    _, valid = pair_masks(qo, qv, ro, rv, "within_video")
    masked = torch.where(valid, scores, torch.full_like(scores, float("nan")))
    by_desc = descriptor_counts(qd, qo, qv, rd, ro, rv, "within_video")
    by_pairs = score_counts(masked, qo, qv, ro, rv, "within_video")
    assert torch.equal(by_desc.tp, by_pairs.tp) and torch.equal(by_desc.matches, by_pairs.matches)
    with pytest.raises(ValueError, match="NaN"):
        score_counts(masked, qo, qv, ro, rv, "cross_video")


def test_counts_over_videos_sum_to_one_call():
    (qd, qo, qv), (rd, ro, rv) = _descriptors(make_dataset(seed=4), 2)
    whole = descriptor_counts(qd, qo, qv, rd, ro, rv, "within_video")
    parts = []
    for video in qv.unique():
        q, r = qv == video, rv == video
        parts.append(descriptor_counts(qd[q], qo[q], qv[q], rd[r], ro[r], rv[r], "within_video"))
    assert torch.equal(sum(p.tp for p in parts), whole.tp) and torch.equal(sum(p.matches for p in parts), whole.matches)
    assert sum(int(p.gt) for p in parts) == int(whole.gt)


def test_video_with_one_object_has_only_positives():
    frames = np.random.default_rng(5).normal(size=(6, DIM))
    data = {"solo": {3: frames / np.linalg.norm(frames, axis=1, keepdims=True)}}
    (qd, qo, qv), (rd, ro, rv) = _descriptors(data, 1)
    counts = descriptor_counts(qd, qo, qv, rd, ro, rv, "within_video")
    assert int(counts.gt) == 9 and torch.equal(counts.tp, counts.matches)
    assert pr_summary(*counts)["curve"]["precision"] == [1.0] * 51


def test_empty_sets_give_zero_counts():
    empty = torch.zeros(0, 4)
    labels = torch.zeros(0, dtype=torch.long)
    counts = descriptor_counts(
        empty, labels, labels, torch.randn(3, 4), torch.arange(3), torch.zeros(3, dtype=torch.long)
    )
    assert counts.tp.shape == (51,) and counts.matches.sum() == 0 and int(counts.gt) == 0
    assert evaluation_items(tracks_of({"v": {1: np.eye(3, DIM)}})) == []


def test_bad_inputs_are_named():
    q = torch.randn(3, 4)
    lab = torch.arange(3)
    with pytest.raises(ValueError, match="negatives"):
        descriptor_counts(q, lab, lab, q, lab, lab, "other_video")
    with pytest.raises(ValueError, match="query_desc and ref_desc must have the same dimension"):
        descriptor_counts(q, lab, lab, torch.randn(3, 5), lab, lab)
    with pytest.raises(ValueError, match="ref_obj must be a 1-D tensor of 3 labels"):
        descriptor_counts(q, lab, lab, q, torch.arange(2), lab)
    with pytest.raises(ValueError, match="query_video must hold integer labels"):
        descriptor_counts(q, lab, lab.float(), q, lab, lab)
    with pytest.raises(ValueError, match="query_desc contains NaN"):
        descriptor_counts(torch.full((3, 4), float("nan")), lab, lab, q, lab, lab)
    with pytest.raises(ValueError, match=r"scores must be a float tensor \[Q, R\]"):
        score_counts(torch.rand(3), lab, lab, lab, lab)


def test_evaluate_functions_summarise_the_counts():
    gen = torch.Generator().manual_seed(6)
    q, r = torch.randn(12, 4, generator=gen), torch.randn(9, 4, generator=gen)
    qo, ro = torch.randint(0, 3, (12,), generator=gen), torch.randint(0, 3, (9,), generator=gen)
    qv, rv = torch.randint(0, 2, (12,), generator=gen), torch.randint(0, 2, (9,), generator=gen)
    out = evaluate_descriptors(q, qo, qv, r, ro, rv, "cross_video")
    assert out == pr_summary(*descriptor_counts(q, qo, qv, r, ro, rv, "cross_video"))
    scores = torch.nn.functional.normalize(q, dim=1) @ torch.nn.functional.normalize(r, dim=1).T
    assert evaluate_scores(scores, qo, qv, ro, rv, "cross_video") == out
    assert evaluate_scores(scores, qo, qv, ro, rv) == evaluate_descriptors(q, qo, qv, r, ro, rv)
