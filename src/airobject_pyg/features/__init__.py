"""Keypoint backends (SIFT, ORB + TEBLID, SuperPoint, XFeat, semantic keypoints from an ImageNet CNN), the crop
embedding, the grouping of a frame's keypoints by object (`objects`), the per-frame extraction (`extraction`) and
the per-video extraction cache (`cache`, its files: `cache_format`)."""

from airobject_pyg.features.base import KeypointBackend, check_image, keep_strongest
from airobject_pyg.features.cache import ExtractStats, FeatureCache
from airobject_pyg.features.cache_format import CacheError, VideoFeatures, settings_key
from airobject_pyg.features.cnn import EfficientNetLite
from airobject_pyg.features.crops import CropEmbedder
from airobject_pyg.features.extraction import extract_frame, extract_frames
from airobject_pyg.features.objects import ObjectPoints, object_points
from airobject_pyg.features.opencv import SIFT, ORBTeblid
from airobject_pyg.features.semantic import GridKeypoints, SemanticKeypoints
from airobject_pyg.features.superpoint import SuperPoint, SuperPointNet
from airobject_pyg.features.xfeat import XFeat

__all__ = [
    "CacheError",
    "CropEmbedder",
    "EfficientNetLite",
    "GridKeypoints",
    "SemanticKeypoints",
    "ExtractStats",
    "FeatureCache",
    "KeypointBackend",
    "ORBTeblid",
    "ObjectPoints",
    "SIFT",
    "SuperPoint",
    "SuperPointNet",
    "VideoFeatures",
    "XFeat",
    "check_image",
    "extract_frame",
    "extract_frames",
    "keep_strongest",
    "object_points",
    "settings_key",
]
