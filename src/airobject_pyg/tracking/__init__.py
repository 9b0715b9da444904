"""Global object tracking with streaming AirObject descriptors, an object memory, and tracking evaluation."""

from airobject_pyg.tracking.association import gated_assignment
from airobject_pyg.tracking.kalman import BoxKalman
from airobject_pyg.tracking.regions import BoxMask, mask_iou
from airobject_pyg.tracking.streaming import FrameObservation, ObjectState, StreamingDescriber
from airobject_pyg.tracking.tracker import Association, Track, Tracker, TrackerStats, TrackStatus

__all__ = [
    "Association",
    "BoxKalman",
    "BoxMask",
    "FrameObservation",
    "ObjectState",
    "StreamingDescriber",
    "Track",
    "TrackStatus",
    "Tracker",
    "TrackerStats",
    "gated_assignment",
    "mask_iou",
]
