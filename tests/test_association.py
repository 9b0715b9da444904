"""The association (issue 17): gated assignment against a brute-force reference and the issue's example, gates that
exclude, SORT's Kalman filter against hand-computed values, box-crop masks against full frames, and the track
states (tentative, active, lost, memory)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from conftest import UnitDescriber
from conftest import unit_observation as obs
from hypothesis import given, settings
from hypothesis import strategies as st

from airobject_pyg.tracking import Association, BoxKalman, BoxMask, Tracker, TrackStatus
from airobject_pyg.tracking.association import gated_assignment
from airobject_pyg.tracking.kalman import box_to_measurement, state_to_box
from airobject_pyg.tracking.regions import box_iou, mask_iou
from airobject_pyg.tracking.streaming import StreamingDescriber


def normalize(vector) -> np.ndarray:
    vector = np.asarray(vector, dtype=np.float64)
    return vector / np.linalg.norm(vector)


def box_mask(x0: int, y0: int = 2, size: int = 6, shape=(20, 60)) -> np.ndarray:
    mask = np.zeros(shape, bool)
    mask[y0 : y0 + size, x0 : x0 + size] = True
    return mask


def tracker(method="single_frame", **settings) -> Tracker:
    describer = None if method == "iou" else UnitDescriber()
    return Tracker(describer, None, None, method=method, association=Association(**settings))


# --- gated assignment ------------------------------------------------------------------------------------------


def best_total(gain: np.ndarray, candidates: np.ndarray) -> float:
    """The slow reference: the largest summed gain over every one-to-one set of candidate pairs."""
    n, m = gain.shape
    best = 0.0
    for k in range(min(n, m) + 1):
        for rows in itertools.combinations(range(n), k):
            for cols in itertools.permutations(range(m), k):
                if all(candidates[r, c] for r, c in zip(rows, cols)):
                    best = max(best, sum(gain[r, c] for r, c in zip(rows, cols)))
    return best


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 4), st.integers(0, 9), st.integers(0, 10**6))
def test_gated_assignment_finds_the_best_set_of_candidate_pairs(n, m, seed):
    rng = np.random.default_rng(seed)
    gain = rng.uniform(-0.5, 1.0, size=(n, m))
    candidates = rng.random((n, m)) < 0.6
    pairs = gated_assignment(gain, candidates)
    assert all(candidates[r, c] for r, c in pairs)
    assert len({r for r, _ in pairs}) == len(pairs) == len({c for _, c in pairs})
    assert sum(gain[r, c] for r, c in pairs) == pytest.approx(best_total(gain, candidates))


def test_a_pair_below_the_threshold_cannot_displace_a_confident_one():
    # The example: known objects 1 and 2; mask A at cosine 0.86 / 0.51, mask B at 0.60 / -0.30; 0.55.
    cosine = np.array([[0.86, 0.51], [0.60, -0.30]])
    assert gated_assignment(cosine - 0.55, cosine >= 0.55) == [(0, 0)]
    known = tracker(reid_threshold=0.55)
    assert known.assign([box_mask(0), box_mask(20)], [obs([1.0, 0, 0]), obs([0, 1.0, 0])]) == [1, 2]
    known.assign([], [])  # both leave; they come back elsewhere, so step 2 (descriptors alone) decides
    a = [0.86, 0.51, np.sqrt(1 - 0.86**2 - 0.51**2)]  # cosines 0.86 / 0.51 with objects 1 / 2
    b = [0.60, -0.30, np.sqrt(1 - 0.60**2 - 0.30**2)]
    assert known.assign([box_mask(40), box_mask(50)], [obs(a), obs(b)]) == [1, 3]


def test_gates_exclude_pairs_beyond_them():
    same = [obs([1.0, 0.0]), obs([1.0, 0.0])]
    gated = tracker(iou_gate=0.3, cosine_gate=0.5, reid_threshold=1.0)
    assert gated.assign([box_mask(0), box_mask(30)], same) == [1, 2]
    # A 1-pixel shift keeps the overlap; the other track is beyond the IoU gate whatever its descriptor.
    assert gated.assign([box_mask(31), box_mask(1)], same) == [2, 1]
    # Overlapping, but beyond the cosine gate: not a continuation (and the threshold 1.0 blocks step 2).
    assert gated.assign([box_mask(1)], [obs([0.0, 1.0])]) == [3]
    iou = tracker("iou", iou_gate=0.5)
    assert iou.assign([box_mask(0)], [None]) == [1]
    assert iou.assign([box_mask(3)], [None]) == [2]  # IoU 18 / 54 < 0.5
    with pytest.raises(ValueError, match="iou_gate must be > 0"):
        Association(iou_gate=0)
    with pytest.raises(ValueError, match=r"reid_threshold must be a number in \[-1.0, 1.0\], got 2"):
        Association(reid_threshold=2)
    with pytest.raises(ValueError, match="overlap must be one of"):
        Association(overlap="centre")


# --- the Kalman filter -------------------------------------------------------------------------------------------


def test_the_kalman_filter_against_hand_computed_values():
    box = (0.0, 0.0, 10.0, 20.0)  # centre (5, 10), area 200, aspect 0.5
    np.testing.assert_allclose(box_to_measurement(box), [5, 10, 200, 0.5])
    np.testing.assert_allclose(state_to_box(np.array([5, 10, 200, 0.5])), box)
    kf = BoxKalman(box)
    assert kf.predict() == pytest.approx(box)  # no velocity yet
    # P after one prediction: u gets 10 (initial) + 10,000 (its velocity) + 1 (process noise).
    assert kf.P[0, 0] == pytest.approx(10011) and kf.P[0, 4] == pytest.approx(10000)
    assert kf.P[4, 4] == pytest.approx(10000.01)
    kf.update((2.0, 0.0, 12.0, 20.0))  # moved 2 px right: innovation 2 on u, S = 10011 + 1 (measurement noise)
    assert kf.x[0] == pytest.approx(5 + 2 * 10011 / 10012)
    assert kf.x[4] == pytest.approx(2 * 10000 / 10012)
    assert kf.x[1] == pytest.approx(10) and kf.x[5] == pytest.approx(0)
    u, du = kf.x[0], kf.x[4]
    predicted = kf.predict()
    assert (predicted[0] + predicted[2]) / 2 == pytest.approx(u + du)
    kf = BoxKalman((0.0, 0.0, 10.0, 20.0))  # a box moving 3 px a frame: the filter learns the velocity
    for t in range(1, 30):
        kf.predict()
        kf.update((3.0 * t, 0.0, 3.0 * t + 10, 20.0))
    assert kf.predict()[0] == pytest.approx(90, abs=0.5)


def test_a_shrinking_box_stops_at_zero_area():
    kf = BoxKalman((0.0, 0.0, 10.0, 10.0))
    kf.x[6] = -500.0  # area velocity that would make the area negative
    kf.predict()
    assert kf.x[2] == pytest.approx(100)
    with pytest.raises(ValueError, match="positive width and height"):
        BoxKalman((0.0, 0.0, 0.0, 5.0))


# --- box-crop masks ----------------------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**6))
def test_box_masks_give_the_iou_of_full_frames(seed):
    rng = np.random.default_rng(seed)
    masks = [rng.random((12, 16)) < rng.uniform(0, 0.3) for _ in range(4)]
    for m in masks:
        m[: rng.integers(0, 12)] = False
    boxed = [BoxMask.from_mask(m) for m in masks]
    assert all(np.array_equal(b.full(), m) for b, m in zip(boxed, masks))
    reference = np.array(
        [[(a & b).sum() / (a | b).sum() if (a | b).any() and (a & b).any() else 0.0 for b in masks] for a in masks]
    )
    np.testing.assert_allclose(mask_iou(boxed, boxed), reference)
    dx, dy = (int(v) for v in rng.integers(-8, 9, size=2))
    expected = np.roll(np.roll(masks[0], dy, 0), dx, 1)  # rolled, then what wrapped around cut off
    expected[: max(dy, 0)] = expected[expected.shape[0] + min(dy, 0) :] = False
    expected[:, : max(dx, 0)] = expected[:, expected.shape[1] + min(dx, 0) :] = False
    assert np.array_equal(boxed[0].shifted(dx, dy).full(), expected)


def test_box_iou_known_answers():
    np.testing.assert_allclose(box_iou([[0, 0, 2, 2]], [[1, 0, 3, 2], [5, 5, 6, 6]]), [[2 / 6, 0]])
    assert box_iou(np.zeros((0, 4)), [[0, 0, 1, 1]]).shape == (0, 1)


# --- track states ------------------------------------------------------------------------------------------------

E = np.eye(4)


def test_a_lost_track_is_found_again_by_its_descriptor_after_a_gap():
    known = tracker(reid_threshold=0.9, max_age=2)
    assert known.assign([box_mask(0), box_mask(20)], [obs(E[0]), obs(E[1])]) == [1, 2]
    assert known.assign([box_mask(1)], [obs(E[0])]) == [1]  # object 2 is lost
    assert known.tracks[1].status is TrackStatus.LOST
    for _ in range(3):
        known.assign([box_mask(1)], [obs(E[0])])
    assert known.tracks[1].status is TrackStatus.MEMORY and known.tracks[1].kalman is None
    # It comes back elsewhere (no overlap): found by its descriptor; a new object starts identity 3.
    assert known.assign([box_mask(40), box_mask(1), box_mask(30)], [obs(E[1]), obs(E[0]), obs(E[2])]) == [2, 1, 3]
    assert known.tracks[1].status is TrackStatus.ACTIVE and known.tracks[1].kalman is not None
    assert known.stats.reidentified == 1 and known.summary()["2"]["frames"] == [0, 5]


class MeanDescriber(UnitDescriber):
    """A stand-in whose descriptor grows: the normalised sum of an object's observed vectors."""

    method = "mean_of_frames"
    merge = StreamingDescriber.merge

    def add(self, state, obs):
        total = state.embedding_sums.get("sum")
        state.embedding_sums["sum"] = obs.descriptor.clone() if total is None else total + obs.descriptor
        state.frames += 1

    def describe(self, states):
        return F.normalize(torch.stack([s.embedding_sums["sum"] for s in states]), dim=1)


def growing(reid_frames: int) -> Tracker:
    return Tracker(
        MeanDescriber(),
        None,
        None,
        method="mean_of_frames",
        association=Association(reid_threshold=0.9, max_age=0, reid_frames=reid_frames),
    )


RETURNING = normalize([1.0, 1.2, 0.0, 0.0])  # an object back after a gap, its first frame unlike its past (cos 0.64)


def test_a_young_identity_is_taken_in_by_the_one_its_growing_descriptor_finds():
    """``reid_frames``: a returning object missed by its first frame's descriptor (cosine 0.64 < 0.9) gets a new
    identity, then its descriptor over 2 frames (cosine 0.906) finds the old one, which goes on from that frame; the
    young identity keeps the frame it had. Without it (0) the new identity stays."""
    for reid_frames, expected in ((5, [1, 1]), (0, [2, 2])):
        known = growing(reid_frames)
        assert known.assign([box_mask(0)], [obs(E[0])]) == [1]
        assert known.assign([], []) == []  # away: lost, then in the memory
        assert known.assign([box_mask(40)], [obs(RETURNING)]) == [2]
        assert [known.assign([box_mask(40)], [obs(E[0])])[0] for _ in range(2)] == expected
    assert known.stats.merged == 0
    known = growing(5)
    for mask, vector in ((box_mask(0), E[0]), (None, None), (box_mask(40), RETURNING), (box_mask(40), E[0])):
        known.assign([mask] if mask is not None else [], [obs(vector)] if vector is not None else [])
    assert known.stats.merged == 1 and known.stats.identities == 2
    young, old = known.tracks[1], known.tracks[0]
    assert young.status is TrackStatus.MERGED and young.merged_into == 1 and old.status is TrackStatus.ACTIVE
    assert known.summary()["2"]["frames"] == [2] and known.summary()["1"]["frames"] == [0, 3]
    assert old.state.frames == 3 and old.kalman is not None
    assert all(young.id not in tracks for tracks in known._by_status.values())  # it ends: no frame visits it


def test_a_track_confirmed_and_taken_in_in_one_frame_never_gives_out_its_identity():
    """With ``min_hits=2`` a returning object is tentative (id 0) for a frame; confirmed, its 2-frame descriptor finds
    the old identity in the same frame: the old id is given, the new one never appears."""
    known = Tracker(
        MeanDescriber(),
        None,
        None,
        method="mean_of_frames",
        association=Association(reid_threshold=0.9, max_age=0, min_hits=2, reid_frames=5),
    )
    assert [known.assign([box_mask(0)], [obs(E[0])])[0] for _ in range(2)] == [0, 1]
    assert known.assign([], []) == []
    assert known.assign([box_mask(40)], [obs(RETURNING)]) == [0]
    assert known.assign([box_mask(40)], [obs(E[0])]) == [1]
    assert known.stats.merged == 1 and list(known.summary()) == ["1"]
    assert known.summary()["1"]["frames"] == [1, 4]


def test_a_young_identity_is_never_taken_in_by_one_seen_beside_it():
    """An identity seen in a frame after the young one appeared is another object, whatever the cosine."""
    known = growing(5)
    assert known.assign([box_mask(0)], [obs(E[0])]) == [1]
    assert known.assign([box_mask(1), box_mask(40)], [obs(E[0]), obs(RETURNING)]) == [1, 2]  # side by side
    assert known.assign([box_mask(41)], [obs(E[0])]) == [2]  # 1 is gone; 2's descriptor now near 1's
    assert known.assign([box_mask(41)], [obs(E[0])]) == [2]
    assert known.stats.merged == 0


def test_a_tentative_track_that_never_confirms_leaves_no_identity():
    known = tracker(min_hits=3, reid_threshold=0.9)
    assert known.assign([box_mask(0)], [obs(E[0])]) == [0]
    assert known.assign([box_mask(1), box_mask(30)], [obs(E[0]), obs(E[1])]) == [0, 0]  # 30: seen once
    assert known.assign([box_mask(2)], [obs(E[0])]) == [1]  # third frame: confirmed
    assert known.assign([box_mask(3)], [obs(E[0])]) == [1]
    assert known.stats.identities == 1 and known.stats.dropped == 1 and len(known.tracks) == 1
    assert known.summary()["1"]["frames"] == [2, 3]


def test_the_iou_baseline_compares_with_the_last_mask_of_every_object_it_has_seen():
    iou = tracker("iou", iou_gate=0.3, max_age=1)
    assert iou.assign([box_mask(0), box_mask(20)], [None, None]) == [1, 2]
    assert iou.assign([box_mask(21)], [None]) == [2]
    for _ in range(4):
        iou.assign([box_mask(21)], [None])
    assert iou.tracks[0].status is TrackStatus.MEMORY
    assert iou.assign([box_mask(21), box_mask(1)], [None, None]) == [2, 1]  # back where it left


def test_a_track_whose_mask_jumps_past_step_1s_gate_is_kept_by_step_2s_overlap_gate():
    """``reid_iou_gate``: a mask moved 3 px (IoU 18 / 54 with its last mask, under ``iou_gate`` 0.5) whose descriptor
    is unlike its past (cosine 0 < 0.9) starts a new identity unless step 2's overlap gate lets it continue."""
    for reid_iou_gate, expected in ((None, 2), (0.5, 2), (0.3, 1)):
        jumping = tracker(iou_gate=0.5, cosine_gate=-1.0, reid_threshold=0.9, reid_iou_gate=reid_iou_gate)
        assert jumping.assign([box_mask(0)], [obs(E[0])]) == [1]
        assert jumping.assign([box_mask(3)], [obs(E[1])]) == [expected]
    # The same for IoU-only association, which has no descriptor for step 2.
    for reid_iou_gate, expected in ((None, 2), (0.3, 1)):
        iou = tracker("iou", iou_gate=0.5, reid_iou_gate=reid_iou_gate)
        assert iou.assign([box_mask(0)], [None]) == [1]
        assert iou.assign([box_mask(3)], [None]) == [expected]
    # A pair of another object that overlaps less than the gate still starts its own identity.
    two = tracker(iou_gate=0.5, cosine_gate=-1.0, reid_threshold=0.9, reid_iou_gate=0.3)
    assert two.assign([box_mask(0)], [obs(E[0])]) == [1]
    assert two.assign([box_mask(5)], [obs(E[1])]) == [2]  # IoU 6 / 66
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="reid_iou_gate must be"):
            Association(reid_iou_gate=bad)


def test_a_mask_without_a_descriptor_continues_by_overlap_but_starts_nothing():
    known = tracker(reid_threshold=0.9)
    assert known.assign([box_mask(0)], [obs(E[0])]) == [1]
    assert known.assign([box_mask(1), box_mask(30)], [None, None]) == [1, 0]
    assert known.stats.untracked == 1
    assert known.assign([np.zeros((20, 60), bool)], [obs(E[0])]) == [0]  # an empty mask


def test_the_blind_gate_is_the_overlap_gate_of_pairs_no_cosine_checks():
    """A mask moved 3 px (IoU 18 / 54 with its last mask, under ``iou_gate`` 0.5): without a descriptor it continues
    its track only where ``blind_iou_gate`` lets it (else it is untracked); with an unlike descriptor (a pair the
    cosine checks) it is a new identity whatever the blind gate."""
    for blind, expected in ((None, 0), (0.5, 0), (0.3, 1)):
        one = tracker(iou_gate=0.5, cosine_gate=-1.0, reid_threshold=0.9, blind_iou_gate=blind)
        assert one.assign([box_mask(0)], [obs(E[0])]) == [1]
        assert one.assign([box_mask(3)], [None]) == [expected]
        assert one.stats.untracked == (expected == 0)
        checked = tracker(iou_gate=0.5, cosine_gate=-1.0, reid_threshold=0.9, blind_iou_gate=blind)
        assert checked.assign([box_mask(0)], [obs(E[0])]) == [1]
        assert checked.assign([box_mask(3)], [obs(E[1])]) == [2]
    # A track without a descriptor (start_without_descriptor) against a described mask: a blind pair too.
    undescribed = tracker(iou_gate=0.5, reid_threshold=0.9, blind_iou_gate=0.3, start_without_descriptor=True)
    assert undescribed.assign([box_mask(0)], [None]) == [1]
    assert undescribed.assign([box_mask(3)], [obs(E[1])]) == [1]
    # Step 2's overlap part too (a lost track): reid_iou_gate for checked pairs, the blind gate for the others.
    for blind, expected in ((None, 0), (0.1, 1)):
        lost = tracker(iou_gate=0.5, cosine_gate=-1.0, reid_threshold=0.9, reid_iou_gate=0.5, blind_iou_gate=blind)
        assert lost.assign([box_mask(0)], [obs(E[0])]) == [1]
        lost.assign([], [])
        assert lost.assign([box_mask(4)], [None]) == [expected]  # IoU 12 / 60
    # IoU-only association has iou_gate for its pairs (none is checked by a cosine) and reads no blind gate.
    iou = tracker("iou", iou_gate=0.5, blind_iou_gate=0.1)
    assert iou.assign([box_mask(0)], [None]) == [1]
    assert iou.assign([box_mask(3)], [None]) == [2]
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="blind_iou_gate must be"):
            Association(blind_iou_gate=bad)


@pytest.mark.parametrize("method", ["single_frame", "iou"])
def test_with_start_without_descriptor_such_a_mask_starts_a_track_described_once_it_can_be(method):
    """Object 2 has no descriptor in its first two frames: it gets an identity, is followed by overlap, takes its
    first descriptor in frame 3 and is then re-identified by it after an absence, elsewhere. Undescribed, a lost
    track is never re-identified by descriptor, even at reid_threshold -1: its mask elsewhere is a new identity."""
    settings = dict(iou_gate=0.3, reid_threshold=0.9, start_without_descriptor=True)
    one = tracker(method, **settings)
    described = (lambda e: None) if method == "iou" else obs
    assert one.assign([box_mask(0), box_mask(30)], [described(E[0]), None]) == [1, 2]
    assert one.assign([box_mask(1), box_mask(31)], [described(E[0]), None]) == [1, 2]
    assert one.stats.untracked == 0
    assert one.assign([box_mask(1), box_mask(32)], [described(E[0]), described(E[1])]) == [1, 2]
    one.assign([], [])
    if method != "iou":
        assert one.assign([box_mask(50)], [obs(E[1])]) == [2]  # found again by its descriptor, far from its last box
        assert one.tracks[1].state.frames == 2
    never = tracker("single_frame", iou_gate=0.3, reid_threshold=-1.0, start_without_descriptor=True)
    assert never.assign([box_mask(0)], [None]) == [1]
    never.assign([], [])
    assert never.assign([box_mask(50)], [obs(E[0])]) == [2]
    with pytest.raises(ValueError, match="start_without_descriptor must be true or false, got 1"):
        Association(start_without_descriptor=1)
