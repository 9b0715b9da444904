"""The PR metric: known answers, a slow numpy reference, accumulation, and error paths."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from airobject_pyg.eval.metrics import THRESHOLDS, pr_counts, pr_summary


def reference_counts(scores, positive, valid, thresholds, decimals):
    """One threshold and one pair at a time, the obvious way."""
    scores = np.asarray(scores, dtype=np.float64).ravel()
    positive = np.asarray(positive).ravel()
    valid = np.ones_like(positive) if valid is None else np.asarray(valid).ravel()
    if decimals is not None:
        scores = np.round(scores, decimals)
    tp, matches = [], []
    for rho in thresholds:
        t = m = 0
        for s, p, v in zip(scores, positive, valid):
            if v and s > rho:
                m += 1
                t += int(p)
        tp.append(t)
        matches.append(m)
    gt = int(sum(int(p) for p, v in zip(positive, valid) if v))
    return tp, matches, gt


def test_thresholds_are_the_authors():
    assert THRESHOLDS.numel() == 51
    assert THRESHOLDS.tolist() == [i / 50 for i in range(51)]
    assert torch.allclose(THRESHOLDS, torch.linspace(0, 1, 51, dtype=torch.float64))


@pytest.mark.parametrize("decimals", [None, 4])
def test_counts_match_reference_on_random_scores(decimals):
    gen = torch.Generator().manual_seed(0)
    scores = torch.rand(23, 17, generator=gen, dtype=torch.float64) * 2.4 - 1.2
    positive = torch.rand(23, 17, generator=gen) < 0.3
    valid = torch.rand(23, 17, generator=gen) < 0.7
    for mask in (None, valid):
        tp, matches, gt = pr_counts(scores, positive, mask, decimals=decimals)
        ref_tp, ref_matches, ref_gt = reference_counts(scores, positive, mask, THRESHOLDS.tolist(), decimals)
        assert tp.tolist() == ref_tp
        assert matches.tolist() == ref_matches
        assert int(gt) == ref_gt


def test_match_is_strict_and_scores_are_rounded():
    thresholds = torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64)
    scores = torch.tensor([0.5, 0.50004, 0.50006, 1.0])
    positive = torch.tensor([True, True, True, True])
    rounded = pr_counts(scores, positive, thresholds=thresholds)
    # rounded to 4 decimals: 0.5, 0.5, 0.5001, 1.0 -> only 0.5001 and 1.0 are > 0.5, nothing is > 1.
    assert rounded.matches.tolist() == [4, 2, 0]
    raw = pr_counts(scores, positive, thresholds=thresholds, decimals=None)
    assert raw.matches.tolist() == [4, 3, 0]


def test_float32_round_off_above_one_is_no_match_at_one():
    above_one = torch.nextafter(torch.tensor([1.0]), torch.tensor([2.0]))  # a cosine of 1 plus float32 round-off
    positive = torch.ones(1, dtype=torch.bool)
    assert pr_counts(above_one, positive).matches[-1] == 0
    assert pr_counts(above_one, positive, decimals=None).matches[-1] == 1


def test_summary_known_answer_three_thresholds():
    thresholds = torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64)
    out = pr_summary(torch.tensor([3, 2, 0]), torch.tensor([6, 2, 0]), 4, thresholds)
    # P = [3/6, 2/2, 1 (no match)], R = [3/4, 2/4, 0]
    assert out["curve"]["precision"] == [0.5, 1.0, 1.0]
    assert out["curve"]["recall"] == [0.75, 0.5, 0.0]
    # area = (0.75 - 0.5)(0.5 + 1)/2 + (0.5 - 0)(1 + 1)/2 = 0.1875 + 0.5
    assert out["pr_auc"] == pytest.approx(0.6875, abs=1e-15)
    assert out["curve"]["f1"] == pytest.approx([0.6, 2 / 3, 0.0])
    assert out["threshold"] == 0.5
    assert out["f1"] == pytest.approx(2 / 3)
    assert (out["precision"], out["recall"]) == (1.0, 0.5)
    assert out["curve"]["thresholds"] == [0.0, 0.5, 1.0]
    p, r = np.array(out["curve"]["precision"]), np.array(out["curve"]["recall"])
    assert out["pr_auc"] == pytest.approx(np.trapezoid(p[::-1], r[::-1]))


def test_summary_is_plain_python():
    out = pr_summary(torch.tensor([3, 2, 0]), torch.tensor([6, 2, 0]), torch.tensor(4), torch.tensor([0.0, 0.5, 1.0]))
    for key in ("pr_auc", "precision", "recall", "f1", "threshold"):
        assert type(out[key]) is float
    for values in out["curve"].values():
        assert all(type(v) is float for v in values)


def test_perfect_separator_has_area_one():
    gen = torch.Generator().manual_seed(1)
    positive = torch.rand(30, 40, generator=gen) < 0.2
    # positives anywhere in (0.9, 1], negatives at or below 0: every threshold in [0, 0.9) separates them.
    scores = torch.where(positive, 0.9 + 0.1 * torch.rand(30, 40, generator=gen), -torch.rand(30, 40, generator=gen))
    out = pr_summary(*pr_counts(scores, positive))
    # P = 1 everywhere (1 by rule where nothing matches); R = 1 up to 0.88, 0 at 1.0: the area is exactly 1.
    assert out["pr_auc"] == 1.0
    assert out["f1"] == 1.0 and out["threshold"] == 0.0
    assert out["curve"]["recall"][-1] == 0.0


def test_constant_scores_give_the_known_area():
    # All scores 0.5, a quarter positive: P = 0.25, R = 1 up to 0.48, then no match (P = 1, R = 0).
    positive = torch.arange(40) % 4 == 0
    out = pr_summary(*pr_counts(torch.full((40,), 0.5), positive))
    assert out["pr_auc"] == pytest.approx((1 - 0) * (0.25 + 1) / 2)


def test_area_matches_numpy_trapezoid_on_random_curves():
    gen = torch.Generator().manual_seed(2)
    for _ in range(5):
        scores = torch.rand(500, generator=gen) * 2 - 1
        positive = torch.rand(500, generator=gen) < 0.4
        scores = scores + 0.5 * positive
        out = pr_summary(*pr_counts(scores, positive))
        p, r = np.array(out["curve"]["precision"]), np.array(out["curve"]["recall"])
        assert np.all(np.diff(r) <= 0)
        assert out["pr_auc"] == pytest.approx(np.trapezoid(p[::-1], r[::-1]), abs=1e-12)


def test_no_ground_truth_gives_zero_recall_and_area():
    out = pr_summary(*pr_counts(torch.rand(10), torch.zeros(10, dtype=torch.bool)))
    assert out["curve"]["recall"] == [0.0] * 51
    assert out["pr_auc"] == 0.0 and out["f1"] == 0.0


def test_metric_differs_from_torchmetrics_average_precision():
    from torchmetrics.classification import BinaryAveragePrecision

    gen = torch.Generator().manual_seed(5)
    positive = torch.rand(300, generator=gen) < 0.3
    scores = (torch.rand(300, generator=gen) + 0.3 * positive).clamp(max=1)
    ours = pr_summary(*pr_counts(scores, positive))["pr_auc"]
    theirs = float(BinaryAveragePrecision()(scores, positive.long()))
    assert abs(ours - theirs) > 1e-3


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-2, 2, allow_nan=False, width=32), st.booleans(), st.booleans()), max_size=60),
)
def test_counts_properties(pairs):
    scores = torch.tensor([p[0] for p in pairs], dtype=torch.float32)
    positive = torch.tensor([p[1] for p in pairs], dtype=torch.bool)
    valid = torch.tensor([p[2] for p in pairs], dtype=torch.bool)
    counts = pr_counts(scores, positive, valid)
    ref = reference_counts(scores.double(), positive, valid, THRESHOLDS.tolist(), 4)
    assert (counts.tp.tolist(), counts.matches.tolist(), int(counts.gt)) == ref
    assert (counts.tp[1:] <= counts.tp[:-1]).all() and (counts.matches[1:] <= counts.matches[:-1]).all()
    out = pr_summary(*counts)
    assert 0.0 <= out["pr_auc"] <= 1.0
    assert 0.0 <= out["f1"] <= 1.0


def test_bad_inputs_are_named():
    scores = torch.rand(3, 4)
    with pytest.raises(ValueError, match="positive must be a bool tensor"):
        pr_counts(scores, torch.ones(3, 4))
    with pytest.raises(ValueError, match="positive must be a bool tensor"):
        pr_counts(scores, torch.ones(4, 3, dtype=torch.bool))
    with pytest.raises(ValueError, match="valid must be None or a bool tensor"):
        pr_counts(scores, torch.ones(3, 4, dtype=torch.bool), torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="scores must be a floating-point"):
        pr_counts(torch.ones(3, 4, dtype=torch.long), torch.ones(3, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="strictly increasing"):
        pr_counts(scores, torch.ones(3, 4, dtype=torch.bool), thresholds=torch.tensor([0.5, 0.1]))
    with pytest.raises(ValueError, match="NaN"):
        pr_counts(torch.tensor([float("nan")]), torch.ones(1, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"shape \(51,\)"):
        pr_summary(torch.zeros(3), torch.zeros(3), 1)
    with pytest.raises(ValueError, match="inconsistent"):
        pr_summary(torch.tensor([2, 0, 0]), torch.tensor([1, 0, 0]), 5, torch.tensor([0.0, 0.5, 1.0]))


def test_nan_outside_valid_pairs_is_ignored():
    scores = torch.tensor([0.7, float("nan")])
    counts = pr_counts(scores, torch.tensor([True, False]), torch.tensor([True, False]))
    assert int(counts.gt) == 1 and counts.matches[0] == 1
