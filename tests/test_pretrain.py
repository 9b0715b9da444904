"""Pre-training data: homography views (known answers, shared keypoints, determinism), region proposals, optical-flow
pseudo-tracks on a known translation, the COCO image reader, and the generated datasets read back."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from conftest import shared_data

from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.data.pretrain import (
    CocoImages,
    FlowTracks,
    HomographyViews,
    ImageFolder,
    ViewParams,
    carry_mask,
    follow_regions,
    grid_regions,
    photometric,
    random_homography,
    random_view,
    warp_points,
    warp_view,
)
from airobject_pyg.data.pretrain.views import occlude
from airobject_pyg.data.video import DatasetError
from airobject_pyg.features import SIFT


def textured(height: int = 240, width: int = 320, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.integers(0, 256, (height // 6, width // 6), dtype=np.uint8)
    return cv2.GaussianBlur(cv2.resize(noise, (width, height), interpolation=cv2.INTER_CUBIC), (3, 3), 0)


def test_warp_points_is_the_homogeneous_product():
    rng = np.random.default_rng(0)
    homography = random_homography(rng, 320, 240, ViewParams())
    points = rng.uniform(0, 300, (20, 2))
    projected = np.c_[points, np.ones(20)] @ homography.T
    np.testing.assert_allclose(warp_points(points, homography), projected[:, :2] / projected[:, 2:], rtol=1e-9)
    assert warp_points(np.zeros((0, 2)), homography).shape == (0, 2)


def test_a_warped_mask_holds_the_warped_points_of_its_interior():
    rng = np.random.default_rng(1)
    height, width = 240, 320
    mask = np.zeros((height, width), bool)
    mask[60:180, 80:240] = True
    homography = random_homography(rng, width, height, ViewParams())
    _, warped = warp_view(np.zeros((height, width, 3), np.uint8), {1: mask}, homography)
    ys, xs = np.mgrid[65:175:5, 85:235:5]
    interior = np.c_[xs.ravel(), ys.ravel()].astype(np.float64)
    moved = np.round(warp_points(interior, homography)).astype(int)
    inside = (moved[:, 0] >= 0) & (moved[:, 0] < width) & (moved[:, 1] >= 0) & (moved[:, 1] < height)
    assert inside.mean() > 0.5
    assert warped[1][moved[inside, 1], moved[inside, 0]].all()
    outside = np.c_[np.arange(0, 60, 5), np.full(12, 20)].astype(np.float64)  # a row above the mask
    moved_out = np.round(warp_points(outside, homography)).astype(int)
    ok = (moved_out[:, 0] >= 0) & (moved_out[:, 0] < width) & (moved_out[:, 1] >= 0) & (moved_out[:, 1] < height)
    assert not warped[1][moved_out[ok, 1], moved_out[ok, 0]].any()


def test_homographies_respect_their_ranges():
    rng = np.random.default_rng(2)
    params = ViewParams(perspective=0.0, rotation=0.0, scale=(1.0, 1.0), translation=0.0)
    np.testing.assert_allclose(random_homography(rng, 100, 80, params), np.eye(3), atol=1e-9)
    rotated = ViewParams(perspective=0.0, rotation=10.0, scale=(1.0, 1.0), translation=0.0)
    for _ in range(20):
        h = random_homography(rng, 100, 80, rotated)
        angle = np.degrees(np.arctan2(h[1, 0], h[0, 0]))
        assert abs(angle) <= 10.0 + 1e-6 and abs(np.linalg.det(h[:2, :2]) - 1) < 1e-6


def test_two_views_of_a_real_frame_share_most_warped_keypoints():
    image = cv2.imread(str(shared_data() / "davis2017_multi" / "JPEGImages" / "dogs-jump" / "00000.jpg"))
    height, width = image.shape[:2]
    rng = np.random.default_rng(3)
    params = ViewParams(occlusion_prob=0.0)
    full = {1: np.ones((height, width), bool)}
    view_a, _, h_a = random_view(rng, image, full, params)
    view_b, masks_b, h_b = random_view(rng, image, full, params)
    sift = SIFT(max_keypoints=1024)
    kp_a, _ = sift(view_a)
    kp_b, _ = sift(view_b)
    a_to_b = h_b @ np.linalg.inv(h_a)
    projected = warp_points(kp_a, a_to_b)
    col, row = np.round(projected).astype(int).T
    visible = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    visible[visible] &= masks_b[1][row[visible], col[visible]]
    nearest = np.linalg.norm(projected[visible][:, None] - kp_b[None], axis=2).min(1)
    # Measured: about 0.55 of view A's keypoints that land inside view B are re-detected within 3 px there.
    assert (nearest < 3.0).mean() > 0.35


def test_photometric_changes_keep_the_shape_and_the_picture():
    image = cv2.cvtColor(textured(), cv2.COLOR_GRAY2BGR)
    out = photometric(np.random.default_rng(4), image, ViewParams(blur_prob=1.0))
    assert out.shape == image.shape and out.dtype == np.uint8
    assert np.corrcoef(out[..., 0].ravel().astype(float), image[..., 0].ravel().astype(float))[0, 1] > 0.8


def test_an_occluder_is_removed_from_every_mask():
    rng = np.random.default_rng(5)
    image = cv2.cvtColor(textured(), cv2.COLOR_GRAY2BGR)
    masks = {1: np.zeros((240, 320), bool), 2: np.zeros((240, 320), bool)}
    masks[1][50:150, 50:150] = True
    masks[2][100:200, 100:250] = True
    occluded, out = occlude(rng, image, masks, ViewParams(occlusion_prob=1.0))
    changed = (occluded != image).any(axis=2)
    assert changed.any() and masks[1].sum() + masks[2].sum() > out[1].sum() + out[2].sum()
    assert not (out[1] & changed).any() and not (out[2] & changed).any()
    assert (out[1] <= masks[1]).all() and (out[2] <= masks[2]).all()


def test_deterministic_views_per_seed():
    image = cv2.cvtColor(textured(), cv2.COLOR_GRAY2BGR)
    masks = {1: np.ones((240, 320), bool)}
    a = random_view(np.random.default_rng(7), image, masks, ViewParams())
    b = random_view(np.random.default_rng(7), image, masks, ViewParams())
    c = random_view(np.random.default_rng(8), image, masks, ViewParams())
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1][1], b[1][1]) and np.array_equal(a[2], b[2])
    assert not np.array_equal(a[2], c[2])


def test_grid_regions_keep_only_textured_disjoint_cells():
    rng = np.random.default_rng(0)
    flat = np.full((240, 320), 90, np.uint8)
    assert grid_regions(flat, rng) == {}
    half = textured()
    half[:, :160] = 90  # the left half has no texture
    regions = grid_regions(half, rng, rows=3, cols=4)
    assert len(regions) == 6  # the 3 x 2 cells of the right half
    stacked = np.stack(list(regions.values()))
    assert stacked.sum(0).max() == 1 and not stacked[:, :, :160].any()
    assert len(grid_regions(textured(), rng, rows=3, cols=4, max_regions=5)) == 5
    with pytest.raises(ValueError, match=r"grey must have shape \[H, W\]"):
        grid_regions(np.zeros((4, 4, 3), np.uint8), rng)


def _shift(image: np.ndarray, dx: int, dy: int) -> np.ndarray:
    return cv2.warpAffine(image, np.float32([[1, 0, dx], [0, 1, dy]]), image.shape[::-1], borderMode=cv2.BORDER_REFLECT)


def test_flow_tracks_follow_a_known_translation():
    base = textured(seed=1)
    dx, dy = 3, 2
    greys = [_shift(base, dx * t, dy * t) for t in range(5)]
    mask = np.zeros(base.shape, bool)
    mask[80:160, 100:200] = True
    tracks = follow_regions(greys, {1: mask})
    assert len(tracks) == 5
    for t, masks in enumerate(tracks):
        expected = np.zeros_like(mask)
        expected[80 + dy * t : 160 + dy * t, 100 + dx * t : 200 + dx * t] = True
        iou = (masks[1] & expected).sum() / (masks[1] | expected).sum()
        assert iou > 0.97, (t, iou)
        rows, cols = np.nonzero(masks[1])
        assert abs(cols.mean() - (149.5 + dx * t)) < 0.5 and abs(rows.mean() - (119.5 + dy * t)) < 0.5


def test_a_region_that_leaves_the_frame_ends_its_track():
    base = textured(seed=2)
    mask = np.zeros(base.shape, bool)
    mask[100:140, 250:320] = True
    flow = np.zeros((*base.shape, 2), np.float32)
    flow[..., 0] = -60.0  # every pixel of the next frame was 60 px to the left: the content moved right
    moved = carry_mask(mask, flow)
    assert moved.sum() < 0.2 * mask.sum()


def test_coco_images_reader_and_its_errors(tmp_path):
    root = shared_data() / "coco_mini"
    coco = CocoImages(root / "annotations" / "instances.json", root / "images", min_area=1024)
    items = coco.images_list()
    assert 400 < len(items) <= 541 and len({i.name for i in items}) == len(items)
    image, masks = items[0].load()
    assert image.ndim == 3 and masks and all(m.shape == image.shape[:2] and m.sum() > 0 for m in masks.values())
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises((DatasetError, json.JSONDecodeError)):
        CocoImages(bad, root / "images")
    with pytest.raises(DatasetError, match="no such file"):
        CocoImages(tmp_path / "missing.json", root / "images")


def test_coco_images_parts_split_the_images_disjointly_and_key_the_cache():
    root = shared_data() / "coco_mini"
    args = (root / "annotations" / "instances.json", root / "images")
    whole = [i.name for i in CocoImages(*args).images_list()]
    train, val = (CocoImages(*args, part=(p, 2)) for p in (0, 1))
    names = [i.name for i in train.images_list()], [i.name for i in val.images_list()]
    assert names == (whole[0::2], whole[1::2]) and not set(names[0]) & set(names[1])
    assert sorted(names[0] + names[1]) == sorted(whole)
    assert "part" not in CocoImages(*args).identity() and train.identity() != val.identity()
    for bad in ((2, 2), (-1, 2), (0, 0)):
        with pytest.raises(ValueError, match="part must be"):
            CocoImages(*args, part=bad)


def test_homography_views_dataset_is_cached_deterministic_and_read_back(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"f{i}.png"), cv2.cvtColor(textured(seed=i), cv2.COLOR_GRAY2BGR))
    (folder / "flat.png").write_bytes(cv2.imencode(".png", np.full((240, 320), 90, np.uint8))[1].tobytes())
    first = HomographyViews(tmp_path / "a", [ImageFolder(folder)], views=3, max_regions=5)
    again = HomographyViews(tmp_path / "b", [ImageFolder(folder)], views=3, max_regions=5)
    assert first.names() == ["f0", "f1", "f2"] and first.counts()["skipped_without_regions"] == 1
    for name in first.names():
        for sub, suffix in (("JPEGImages", "jpg"), ("Annotations", "png")):
            for t in range(3):
                path = f"{sub}/{name}/{t:05d}.{suffix}"
                assert (first.directory / path).read_bytes() == (again.directory / path).read_bytes()
    video = first.load("f0")
    assert len(video.frames) == 3 and 1 <= len(video.object_ids) <= 5
    cached = HomographyViews(tmp_path / "a", [ImageFolder(folder)], views=3, max_regions=5)
    assert cached.directory == first.directory
    other = HomographyViews(tmp_path / "a", [ImageFolder(folder)], views=2, max_regions=5)
    assert other.directory != first.directory
    with pytest.raises(ValueError, match="views must be >= 2"):
        HomographyViews(tmp_path / "a", [ImageFolder(folder)], views=1)


def test_flow_tracks_dataset_on_real_frames(tmp_path):
    videos = DavisDataset(shared_data() / "davis2016_train", videos=["bear"])
    tracks = FlowTracks(tmp_path, videos, clip_len=4, max_clips=2, max_side=320)
    assert tracks.names() == ["bear_clip00", "bear_clip01"]
    clip = tracks.load("bear_clip00")
    assert len(clip.frames) == 4 and len(clip.frames[0].masks) >= 3
    assert set(clip.frames[-1].masks) <= set(clip.frames[0].masks)


def test_sources_without_any_region_are_a_clear_error(tmp_path):
    folder = tmp_path / "flat"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), np.full((120, 160), 90, np.uint8))
    with pytest.raises(DatasetError, match="no source image gave a region"):
        HomographyViews(tmp_path / "out", [ImageFolder(folder)])
    assert not any((tmp_path / "out").glob("views-*"))  # nothing half-made is left to be read later
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DatasetError, match="holds no image"):
        ImageFolder(empty).images_list()


def test_unlabelled_videos_read_image_folders_and_video_files(tmp_path):
    from airobject_pyg.data.pretrain import UnlabelledVideos

    rng = np.random.default_rng(0)
    (tmp_path / "frames").mkdir()
    for i in range(3):
        cv2.imwrite(str(tmp_path / "frames" / f"{i:03d}.jpg"), rng.integers(0, 255, (64, 80, 3), dtype=np.uint8))
    writer = cv2.VideoWriter(str(tmp_path / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 5, (80, 64))
    for _ in range(4):
        writer.write(rng.integers(0, 255, (64, 80, 3), dtype=np.uint8))
    writer.release()
    videos = UnlabelledVideos(tmp_path, cache=tmp_path / ".decoded")
    assert videos.names() == ["clip", "frames"]
    clip = videos.load("clip")
    assert len(clip.frames) == 4 and (clip.height, clip.width) == (64, 80) and not clip.frames[0].masks
    assert len(videos.load("frames").frames) == 3
    with pytest.raises(DatasetError, match="no video 'other'"):
        videos.load("other")
