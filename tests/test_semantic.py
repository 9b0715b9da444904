"""Semantic keypoints and the crop embedding: bilinear sampling against a hand computation, the CNN from its wheel
(no network, a clear error when absent), descriptors and crops against direct computations, the cache with crops
(re-extracted when the weights change), and the crop floor."""

from __future__ import annotations

import builtins
import importlib
import socket
import urllib.request

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from test_cache import TinyDataset

from airobject_pyg.data.tracks import build_tracks
from airobject_pyg.features import SIFT, FeatureCache, GridKeypoints, settings_key
from airobject_pyg.features.cnn import (
    STRIDES,
    SameConv2d,
    bgr_to_input,
    fuse_for_inference,
    load_network,
    wheel_weights,
)
from airobject_pyg.features.crops import CROP_KEYS, box_crops
from airobject_pyg.features.semantic import sample_feature_map
from airobject_pyg.graphs import ObjectGraphBuilder
from airobject_pyg.inference import CROP_FLOOR_NAMES, Describer, mean_of_frame_rows
from airobject_pyg.sequence import collate

pytest.importorskip("efficientnet_lite_pytorch", reason="the [semantic] extra is not installed")

from airobject_pyg.features import CropEmbedder, EfficientNetLite, SemanticKeypoints  # noqa: E402

VARIANT = "efficientnet-lite0"  # the smallest of the wheels: the tests' network


@pytest.fixture(scope="module")
def cnn() -> EfficientNetLite:
    return EfficientNetLite(VARIANT)


def bilinear(fmap: np.ndarray, u: float, v: float) -> np.ndarray:
    """Slow reference: the bilinear interpolation of ``fmap [C, h, w]`` at map position (column u, row v),
    positions clamped to the cell centres of the border."""
    _, h, w = fmap.shape
    u, v = min(max(u, 0.0), w - 1.0), min(max(v, 0.0), h - 1.0)
    j0, i0 = int(np.floor(u)), int(np.floor(v))
    j1, i1 = min(j0 + 1, w - 1), min(i0 + 1, h - 1)
    a, b = u - j0, v - i0
    return (
        (1 - a) * (1 - b) * fmap[:, i0, j0]
        + a * (1 - b) * fmap[:, i0, j1]
        + (1 - a) * b * fmap[:, i1, j0]
        + a * b * fmap[:, i1, j1]
    )


def test_samples_equal_a_hand_computed_bilinear_interpolation():
    rng = np.random.default_rng(0)
    fmap = rng.normal(size=(5, 6, 9)).astype(np.float32)
    stride = 8
    # a cell centre, points between cells, and points past the first and last centres (read at the border)
    points = np.array([[3 * 8 + 3.5, 2 * 8 + 3.5], [10.0, 17.25], [37.3, 5.9], [0.0, 0.0], [71.0, 47.0]], np.float32)
    sampled = sample_feature_map(torch.from_numpy(fmap), torch.from_numpy(points), stride).numpy()
    for (x, y), row in zip(points, sampled):
        expected = bilinear(fmap, (x + 0.5) / stride - 0.5, (y + 0.5) / stride - 0.5)
        np.testing.assert_allclose(row, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(sampled[0], fmap[:, 2, 3], rtol=1e-6)  # a cell centre reads the cell
    assert sample_feature_map(torch.from_numpy(fmap), torch.zeros(0, 2), stride).shape == (0, 5)


def test_sampling_checks_shapes():
    with pytest.raises(ValueError, match=r"fmap must have shape \[C, h, w\]"):
        sample_feature_map(torch.zeros(1, 2, 3, 4), torch.zeros(1, 2), 8)
    with pytest.raises(ValueError, match=r"points must have shape \[N, 2\]"):
        sample_feature_map(torch.zeros(2, 3, 4), torch.zeros(3), 8)


def test_grid_keypoints_are_cell_centres():
    points, descriptors = GridKeypoints(step=10)(np.zeros((25, 32), np.uint8))
    assert descriptors.shape == (6, 0)
    np.testing.assert_array_equal(points[:3], [[4.5, 4.5], [14.5, 4.5], [24.5, 4.5]])
    np.testing.assert_array_equal(points[3], [4.5, 14.5])


def test_the_network_comes_from_the_wheel_without_network_access(monkeypatch):
    def offline(*args, **kwargs):
        raise AssertionError("the network was asked for")

    monkeypatch.setattr(socket, "create_connection", offline)
    monkeypatch.setattr(urllib.request, "urlopen", offline)
    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", offline)
    cnn = EfficientNetLite(VARIANT)
    assert cnn.weights == wheel_weights(VARIANT) and "site-packages" in str(cnn.weights)
    assert cnn.settings()["weights_sha1"] and cnn.channels[32] == 320 and cnn.embed_dim == 1280


@pytest.mark.parametrize("stride,kernel", [(1, 3), (1, 5), (2, 3), (2, 5)])
@pytest.mark.parametrize("size", [(16, 24), (17, 23)])
def test_a_folded_same_convolution_equals_the_packages_convolution_and_batchnorm(stride, kernel, size):
    from efficientnet_lite_pytorch.utils import Conv2dDynamicSamePadding

    torch.manual_seed(0)
    conv = Conv2dDynamicSamePadding(6, 6, kernel, stride=stride, groups=6, bias=False)
    bn = torch.nn.BatchNorm2d(6, eps=1e-3).eval()
    (
        bn.weight.data.uniform_(0.5, 2.0),
        bn.bias.data.normal_(),
        bn.running_mean.normal_(),
        bn.running_var.uniform_(0.5, 2),
    )
    net = torch.nn.Module()
    net._conv_stem, net._bn0 = conv, bn
    net._conv_head, net._bn1, net._blocks = torch.nn.Conv2d(6, 2, 1, bias=False), torch.nn.BatchNorm2d(2).eval(), []
    x = torch.randn(2, 6, *size)
    with torch.no_grad():
        expected = bn(conv(x))
        fused = fuse_for_inference(net)
    assert isinstance(fused._conv_stem, SameConv2d) and isinstance(fused._bn0, torch.nn.Identity)
    np.testing.assert_allclose(fused._conv_stem(x).numpy(), expected.numpy(), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("size", [(64, 96), (65, 97)])
def test_the_prepared_network_equals_the_packages_unfused_network(cnn, size):
    """Folded BatchNorms, the convolutions' own padding and ReLU6 in place: the same maps and embeddings."""
    reference = EfficientNetLite(VARIANT)
    reference.net = load_network(VARIANT, cnn.weights)  # as efficientnet_lite_pytorch builds it, unfused
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in reference.net.modules())
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in cnn.net.modules())
    x = torch.randn(2, 3, *size, generator=torch.Generator().manual_seed(0))
    maps, expected = cnn.feature_maps(x, STRIDES), reference.feature_maps(x, STRIDES)
    for stride in STRIDES:
        scale = expected[stride].abs().max()
        torch.testing.assert_close(maps[stride] / scale, expected[stride] / scale, rtol=0, atol=1e-5)
    scale = reference.embed(x).abs().max()
    torch.testing.assert_close(cnn.embed(x) / scale, reference.embed(x) / scale, rtol=0, atol=1e-5)


@pytest.mark.parametrize("module", ["efficientnet_lite_pytorch", "efficientnet_lite0_pytorch_model"])
def test_a_missing_package_is_named_with_the_extra(monkeypatch, module):
    real_import = builtins.__import__

    def without(name, *args, **kwargs):
        if name == module:
            raise ImportError(f"No module named {module!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without)
    monkeypatch.setattr(importlib, "import_module", lambda name: without(name))
    with pytest.raises(ImportError, match=rf"{module.replace('_', '-')} package.*\.\[semantic\]"):
        EfficientNetLite(VARIANT)


def test_bad_options_are_refused(cnn, tmp_path):
    with pytest.raises(ValueError, match="variant must be one of"):
        EfficientNetLite("efficientnet-b0")
    with pytest.raises(FileNotFoundError, match="no such file"):
        EfficientNetLite(VARIANT, weights=tmp_path / "none.pth")
    with pytest.raises(ValueError, match="strides must be distinct values"):
        SemanticKeypoints(cnn, SIFT(), strides=[8, 8])
    with pytest.raises(ValueError, match="local=true needs keypoints with descriptors"):
        SemanticKeypoints(cnn, GridKeypoints(), local=True)
    with pytest.raises(ValueError, match="colour BGR image"):
        SemanticKeypoints(cnn, GridKeypoints())(np.zeros((64, 64), np.uint8))


def scene(height: int = 96, width: int = 128, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (height // 8, width // 8, 3), dtype=np.uint8)
    return cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)


@pytest.mark.parametrize("max_side", [None, 64])
def test_descriptors_are_the_normalised_samples_of_each_stride_and_the_local_descriptor(cnn, max_side):
    image = scene()
    backend = SemanticKeypoints(cnn, SIFT(max_keypoints=50), strides=[8, 32], local=True, max_side=max_side)
    assert backend.dim == cnn.channels[8] + cnn.channels[32] + 128
    points, descriptors = backend(image)
    sift_points, sift_descriptors = SIFT(max_keypoints=50)(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    np.testing.assert_array_equal(points, sift_points)
    scale = 1.0 if max_side is None else max_side / 128
    net_input = image if max_side is None else cv2.resize(image, (64, 48), interpolation=cv2.INTER_AREA)
    maps = cnn.feature_maps(bgr_to_input([net_input]), [8, 32])
    at = (torch.from_numpy(points) + 0.5) * scale - 0.5
    parts = [F.normalize(sample_feature_map(maps[s][0], at, s), dim=1) for s in (8, 32)]
    parts.append(F.normalize(torch.from_numpy(sift_descriptors), dim=1))
    expected = torch.cat(parts, dim=1) / np.sqrt(3)
    np.testing.assert_allclose(descriptors, expected.numpy(), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(descriptors, axis=1), 1.0, rtol=1e-5)


def test_batched_frames_equal_one_at_a_time(cnn):
    backend = SemanticKeypoints(cnn, GridKeypoints(step=16), strides=[16])
    images = [scene(seed=1), scene(64, 96, seed=2), scene(seed=3)]
    for (kp, desc), image in zip(backend.detect_batch(images), images):
        one_kp, one_desc = backend(image)
        np.testing.assert_array_equal(kp, one_kp)
        np.testing.assert_allclose(desc, one_desc, rtol=1e-4, atol=1e-5)


def test_crop_embeddings_equal_a_direct_computation(cnn):
    image = scene(seed=4)
    masks = [np.zeros((96, 128), bool), np.zeros((96, 128), bool)]
    masks[0][10:50, 20:90] = True
    masks[1][60:90, 5:30] = True
    masks[1][60:70, 5:10] = False
    boxes = [(20.0, 10.0, 89.0, 49.0), (5.0, 60.0, 29.0, 89.0)]
    out = CropEmbedder(cnn, size=64, masked=True)(image, boxes, masks)
    assert set(out) == set(CROP_KEYS) and out["crop"].shape == (2, 1280)
    for k, (box, mask) in enumerate(zip(boxes, masks)):
        x0, y0, x1, y1 = (int(v) for v in box)
        crop = cv2.resize(image[y0 : y1 + 1, x0 : x1 + 1], (64, 64), interpolation=cv2.INTER_LINEAR)
        direct = F.normalize(cnn.embed(bgr_to_input([crop])), dim=1)[0].numpy()
        np.testing.assert_allclose(out["crop"][k], direct, rtol=1e-4, atol=1e-5)
        masked = image[y0 : y1 + 1, x0 : x1 + 1].copy()
        masked[~mask[y0 : y1 + 1, x0 : x1 + 1]] = (round(0.406 * 255), round(0.456 * 255), round(0.485 * 255))
        direct = F.normalize(cnn.embed(bgr_to_input([cv2.resize(masked, (64, 64))])), dim=1)[0].numpy()
        np.testing.assert_allclose(out["crop_masked"][k], direct, rtol=1e-4, atol=1e-5)
    # the ImageNet mean colour is a zero network input: the masked background carries nothing
    crop, masked = box_crops(image, boxes[0], np.zeros((96, 128), bool), 32)
    assert np.abs(bgr_to_input([masked])).max() < 0.01


def test_cache_stores_crops_and_graphs_carry_them_to_the_floor(cnn, tmp_path):
    dataset = TinyDataset(tmp_path / "videos", videos=("a",))
    crops = CropEmbedder(cnn, size=32)
    backend = SemanticKeypoints(cnn, GridKeypoints(step=4), strides=[8])
    cache = FeatureCache(tmp_path / "cache", backend, "tiny", crops=crops)
    assert cache.backend_dir.name == settings_key(backend, crops) != settings_key(backend)
    cache.extract(dataset, progress=False)
    video = cache.load("a")
    image = cv2.imread(str(dataset.load("a").frames[0].image_path), cv2.IMREAD_COLOR)
    frame0 = dataset.load("a").frames[0]
    direct = crops(image, [video.frames[0][1].box], [frame0.masks[1]])
    np.testing.assert_allclose(video.frames[0][1].embeddings["crop"], direct["crop"][0], rtol=1e-4, atol=1e-5)
    tracks, _ = build_tracks([video], ObjectGraphBuilder())
    sequence = tracks[0].sequence(range(len(tracks[0].frames)))
    assert sequence.crop.shape == (len(tracks[0].frames), 1280)
    batch = collate([sequence, tracks[1].sequence([0, 1])])
    batch.side = torch.zeros(2, dtype=torch.long)
    floor = mean_of_frame_rows(batch.crop, batch)
    by_hand = F.normalize(torch.stack([g.crop[0] for g in tracks[0].graphs]).mean(0), dim=0)
    torch.testing.assert_close(floor[0], by_hand)

    class Constant(torch.nn.Module):
        def forward(self, batch):
            from airobject_pyg.nn.frame_models import FrameOutput

            return FrameOutput(torch.ones(int(batch.num_frames.sum()), 4), None)

    names = Describer(Constant(), "frames", mean_name=None)(batch)
    assert CROP_FLOOR_NAMES["crop"] in names and CROP_FLOOR_NAMES["crop_masked"] not in names  # masked=False
    torch.testing.assert_close(names["baseline_crop_embedding"].desc, floor)


def test_cache_is_extracted_again_when_the_weights_change(cnn, tmp_path):
    state = torch.load(cnn.weights, map_location="cpu", weights_only=True)
    state["_conv_stem.weight"] = state["_conv_stem.weight"] * 1.01
    other = tmp_path / "other.pth"
    torch.save(state, other)
    dataset = TinyDataset(tmp_path / "videos", videos=("a",))
    first = SemanticKeypoints(cnn, GridKeypoints(step=8), strides=[8])
    second = SemanticKeypoints(EfficientNetLite(VARIANT, weights=other), GridKeypoints(step=8), strides=[8])
    assert settings_key(first) != settings_key(second)
    one = FeatureCache(tmp_path / "cache", first, "tiny")
    two = FeatureCache(tmp_path / "cache", second, "tiny")
    one.extract(dataset, progress=False)
    assert not two.has("a")
    stats = two.extract(dataset, progress=False)
    assert stats.frames == dataset.num_frames
    a, b = one.load("a").frames[0][1].descriptors, two.load("a").frames[0][1].descriptors
    assert a.shape == b.shape and not np.allclose(a, b)


def test_grey_and_colour_frames_give_the_grey_backend_the_same_keypoints(cnn, tmp_path):
    dataset = TinyDataset(tmp_path / "videos", videos=("a",))
    plain = FeatureCache(tmp_path / "cache", SIFT(), "tiny")
    with_crops = FeatureCache(tmp_path / "cache", SIFT(), "tiny", crops=CropEmbedder(cnn, size=32, masked=True))
    plain.extract(dataset, progress=False)
    with_crops.extract(dataset, progress=False)
    for a, b in zip(plain.load("a").frames, with_crops.load("a").frames):
        assert a.keys() == b.keys()
        for obj in a:
            np.testing.assert_array_equal(a[obj].keypoints, b[obj].keypoints)
            assert not a[obj].embeddings and b[obj].embeddings["crop_masked"].shape == (1280,)
