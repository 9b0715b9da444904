"""Keypoint backends from OpenCV: SIFT (the default, in every OpenCV build) and ORB + TEBLID (opencv-contrib)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from airobject_pyg.features.base import KeypointBackend, keep_strongest

CONTRIB_PACKAGE = "opencv-contrib-python-headless"


def _keypoint_arrays(keypoints: Sequence[cv2.KeyPoint]) -> tuple[np.ndarray, np.ndarray]:
    """Positions float32 ``[N, 2]`` and responses float32 ``[N]`` of OpenCV keypoints."""
    if len(keypoints) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
    positions = np.asarray(cv2.KeyPoint_convert(keypoints), dtype=np.float32).reshape(-1, 2)
    responses = np.fromiter((k.response for k in keypoints), dtype=np.float32, count=len(keypoints))
    return positions, responses


def _descriptor_array(descriptors: np.ndarray | None, count: int, width: int, dtype: type) -> np.ndarray:
    """OpenCV's descriptors (None or an empty list when there are no keypoints) as ``[count, width]``."""
    if count == 0:
        return np.zeros((0, width), dtype)
    return np.asarray(descriptors, dtype=dtype).reshape(count, width)


class SIFT(KeypointBackend):
    """OpenCV SIFT: 128-D float descriptors (the default backend; no weights, works offline).

    Args:
        max_keypoints: Keep at most this many keypoints, the strongest by response; None for no limit.
        n_octave_layers: Layers per octave (``nOctaveLayers``).
        contrast_threshold: Low-contrast filter (``contrastThreshold``).
        edge_threshold: Edge-response filter (``edgeThreshold``).
        sigma: Blur of the first octave (``sigma``).
        root_sift: RootSIFT (Arandjelovic & Zisserman, CVPR 2012): L1-normalise each descriptor and take the
            square root, so that dot products of the (now unit) descriptors are the Hellinger kernel of the
            histograms; no single large gradient bin dominates a comparison.
    """

    name = "sift"
    dim = 128

    def __init__(
        self,
        max_keypoints: int | None = None,
        n_octave_layers: int = 3,
        contrast_threshold: float = 0.04,
        edge_threshold: float = 10.0,
        sigma: float = 1.6,
        root_sift: bool = False,
    ) -> None:
        super().__init__(max_keypoints)
        self.root_sift = bool(root_sift)
        self.n_octave_layers = int(n_octave_layers)
        self.contrast_threshold = float(contrast_threshold)
        self.edge_threshold = float(edge_threshold)
        self.sigma = float(sigma)
        self._sift = cv2.SIFT_create(
            nfeatures=self.max_keypoints or 0,
            nOctaveLayers=self.n_octave_layers,
            contrastThreshold=self.contrast_threshold,
            edgeThreshold=self.edge_threshold,
            sigma=self.sigma,
        )

    def settings(self) -> dict:
        return {
            "max_keypoints": self.max_keypoints,
            "n_octave_layers": self.n_octave_layers,
            "contrast_threshold": self.contrast_threshold,
            "edge_threshold": self.edge_threshold,
            "sigma": self.sigma,
            "opencv": cv2.__version__,
        } | ({"root_sift": True} if self.root_sift else {})  # plain SIFT keeps the cache key it always had

    def _detect(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        keypoints, descriptors = self._sift.detectAndCompute(grey, None)
        positions, responses = _keypoint_arrays(keypoints)
        descriptors = _descriptor_array(descriptors, len(positions), self.dim, np.float32)
        if self.root_sift:
            descriptors = np.sqrt(descriptors / np.maximum(descriptors.sum(axis=1, keepdims=True), 1e-12))
        # OpenCV keeps ties at the cut-off response, so it may return a few more than nfeatures.
        return keep_strongest(positions, descriptors, responses, self.max_keypoints)


def teblid_module():
    """OpenCV's ``cv2.xfeatures2d`` with TEBLID, or an ImportError naming the package that provides it."""
    module = getattr(cv2, "xfeatures2d", None)
    if module is None or not hasattr(module, "TEBLID_create"):
        raise ImportError(
            f"ORB+TEBLID needs OpenCV's contrib module cv2.xfeatures2d.TEBLID_create, which the installed cv2 "
            f"{cv2.__version__} lacks. Install {CONTRIB_PACKAGE} (pip install 'airobject_pyg[contrib]'), after "
            "uninstalling opencv-python-headless: both provide the cv2 module."
        )
    return module


class ORBTeblid(KeypointBackend):
    """ORB keypoints with TEBLID-256 binary descriptors, the bits unpacked to +-1 floats (256 dims, the paper's D_p).

    Bit ``8 * j + i`` of a descriptor is bit ``7 - i`` (most significant first) of OpenCV's byte ``j``; a set bit is
    +1, a clear bit -1, so the Hamming distance is ``(256 - dot) / 2``.

    Args:
        max_keypoints: At most this many keypoints (ORB's ``nfeatures``), the strongest by response.
        scale_factor: TEBLID's sampling-window scale; 1.0 is the value for ORB keypoints.
        orb_scale_factor: ORB's pyramid decimation ratio (``scaleFactor``).
        n_levels: ORB's pyramid levels (``nlevels``).
        fast_threshold: ORB's FAST threshold (``fastThreshold``).

    Raises:
        ImportError: The installed OpenCV lacks ``cv2.xfeatures2d`` (it is in opencv-contrib-python-headless).
    """

    name = "orb_teblid"
    dim = 256

    def __init__(
        self,
        max_keypoints: int = 1024,
        scale_factor: float = 1.0,
        orb_scale_factor: float = 1.2,
        n_levels: int = 8,
        fast_threshold: int = 20,
    ) -> None:
        super().__init__(max_keypoints)
        if self.max_keypoints is None:
            raise ValueError("ORBTeblid needs a max_keypoints limit (ORB's nfeatures), got None")
        xfeatures2d = teblid_module()
        self.scale_factor = float(scale_factor)
        self.orb_scale_factor = float(orb_scale_factor)
        self.n_levels = int(n_levels)
        self.fast_threshold = int(fast_threshold)
        self._orb = cv2.ORB_create(
            nfeatures=self.max_keypoints,
            scaleFactor=self.orb_scale_factor,
            nlevels=self.n_levels,
            fastThreshold=self.fast_threshold,
        )
        self._teblid = xfeatures2d.TEBLID_create(self.scale_factor, xfeatures2d.TEBLID_SIZE_256_BITS)

    def settings(self) -> dict:
        return {
            "max_keypoints": self.max_keypoints,
            "scale_factor": self.scale_factor,
            "orb_scale_factor": self.orb_scale_factor,
            "n_levels": self.n_levels,
            "fast_threshold": self.fast_threshold,
            "opencv": cv2.__version__,
        }

    def _detect(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # `compute` drops keypoints too close to the border, so positions are read from what it returns.
        keypoints, bits = self._teblid.compute(grey, self._orb.detect(grey, None))
        positions, responses = _keypoint_arrays(keypoints)
        packed = _descriptor_array(bits, len(positions), self.dim // 8, np.uint8)
        descriptors = np.unpackbits(packed, axis=1).astype(np.float32) * 2.0 - 1.0
        return keep_strongest(positions, descriptors, responses, self.max_keypoints)
