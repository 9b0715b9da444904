"""The untrained floor as a temporal encoder: what any learned method must beat (docs/METHOD.md 1.7)."""

from __future__ import annotations

from typing import ClassVar

import torch.nn.functional as F
from torch import Tensor

from airobject_pyg.nn.temporal.pooled import PooledEncoder
from airobject_pyg.nn.temporal.stats import FrameStats


class MeanDescriptor(PooledEncoder):
    """The mean of all a sequence's L2-normalised keypoint descriptors (``batch.x``, every node of every frame), L2.

    No parameters and no frame model: it reads the keypoint descriptors only (``uses_keypoints``), so ``feats`` may
    be None. Every node counts, as in the TCN. Its state is the running sum of the unit descriptors and their count.

    Args:
        d_p: Keypoint descriptor width ``D_p`` (checked, and the output width).

    Shapes:
        - batch.x: ``[N, D_p]``.
        - output: ``[B, D_p]``, unit rows.
    """

    uses_node_features: ClassVar[bool] = False
    uses_keypoints: ClassVar[bool] = True

    def __init__(self, d_p: int) -> None:
        super().__init__(d_p, d_p)

    def frame_terms(self, stats: FrameStats) -> tuple[Tensor, Tensor]:
        """The frame's sum of unit keypoint descriptors, weighted by its node count."""
        return stats.keypoints, stats.counts

    def read(self, mean: Tensor) -> Tensor:
        return F.normalize(mean, dim=1)
