"""Global object tracking with streaming AirObject descriptors, an object memory, and tracking evaluation."""

from airobject_pyg.tracking.streaming import FrameObservation, ObjectState, StreamingDescriber
from airobject_pyg.tracking.tracker import Tracker, TrackerStats, mask_iou

__all__ = ["FrameObservation", "ObjectState", "StreamingDescriber", "Tracker", "TrackerStats", "mask_iou"]
