"""Self-supervised pre-training data from real, unlabelled images and video (the paper's COCO stage, rebuilt).

`HomographyViews`: random homography + photometric + occlusion views of real images, regions from masks or
grid-cell proposals. `FlowTracks`: grid-cell regions followed through video clips by optical flow. Both are
generated once, cached by their settings, and read as DAVIS-layout `VideoDataset` s.
"""

from airobject_pyg.data.pretrain.dataset import FlowTracks, HomographyViews, write_frame
from airobject_pyg.data.pretrain.flow import FlowParams, carry_mask, follow_regions
from airobject_pyg.data.pretrain.proposals import grid_regions
from airobject_pyg.data.pretrain.sources import CocoImages, ImageFolder, SourceImage, UnlabelledVideos, VideoFrames
from airobject_pyg.data.pretrain.views import (
    ViewParams,
    photometric,
    random_homography,
    random_view,
    warp_points,
    warp_view,
)

__all__ = [
    "CocoImages",
    "FlowParams",
    "FlowTracks",
    "HomographyViews",
    "ImageFolder",
    "SourceImage",
    "UnlabelledVideos",
    "VideoFrames",
    "ViewParams",
    "carry_mask",
    "follow_regions",
    "grid_regions",
    "photometric",
    "random_homography",
    "random_view",
    "warp_points",
    "warp_view",
    "write_frame",
]
