"""Pooled temporal encoders: a descriptor read out of a weighted mean, over the sequence's frames, of per-frame terms.

The TCN (both forms), SLP, the 3D baseline, SeqNet over frame descriptors (kernel 1) and the untrained floor pool
per frame before anything else. Each states its pooling once, in two methods:

- `PooledEncoder.frame_terms`: what one frame contributes, ``values [F, S]`` and ``weights [F]``, from its
  statistics (`FrameStats`: the sum of its nodes' ``x_s``, its node count, its descriptor, its keypoints);
- `PooledEncoder.read`: the descriptor ``[B, out_dim]`` from the weighted mean of the values ``[B, S]``.

The state an object starts from is zero (`PooledEncoder.init_state`): ``[S + 1]``, the weighted sum of the values
and, last, the summed weights. A frame updates it by adding its terms (`PooledEncoder.update`), in constant time
whatever the object has seen, and `PooledEncoder.readout` divides and reads. The three uses all go through these:

- `PooledEncoder.forward`, over a batch of sequences: the statistics of every frame of the batch (`frame_stats`),
  the states of the sequences by one scatter-sum of the frames' terms, the readout;
- `PooledEncoder.from_frame_stats`, stage 2 from cached per-frame outputs (`airobject_pyg.lightning.frame_cache`):
  the same from the cached rows;
- streaming (a tracker): ``state = init_state(1)``, then ``state = update(state, stats)`` for each new frame and
  ``readout(state)`` whenever the descriptor is needed; after every frame it equals `forward` over the frames seen.

Sums reorder freely, so the three agree up to float round-off (tests/test_temporal.py).
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch_geometric.data import Batch
from torch_geometric.utils import scatter

from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal.base import TemporalEncoder, num_sequences
from airobject_pyg.nn.temporal.stats import FrameStats, frame_stats
from airobject_pyg.sequence import frame_to_sequence


class PooledEncoder(TemporalEncoder):
    """A temporal encoder whose descriptor is `read` out of the weighted mean of its `frame_terms` (module docstring).

    Subclasses implement `frame_terms` and `read`; everything else (the state, `forward`, `from_frame_stats`) is
    written once, here.

    Attributes:
        state_dim: ``S``, the width of a frame's values (``d_o`` unless a subclass says otherwise); a state is
            ``[.., S + 1]``.

    Shapes:
        - state: ``[K, S + 1]``, one row per object (or sequence).
        - output: ``[B, out_dim]``, unit rows.
    """

    supports_frame_sums = True
    streams = True

    @property
    def state_dim(self) -> int:
        return self.d_o

    def frame_terms(self, stats: FrameStats) -> tuple[Tensor, Tensor]:
        """What each frame contributes: ``values [F, S]`` and ``weights [F]`` (a node count, or 1 per frame)."""
        raise NotImplementedError(f"{type(self).__name__} does not implement frame_terms")

    def read(self, mean: Tensor) -> Tensor:
        """The descriptors ``[B, out_dim]`` from the weighted means of the frames' values ``[B, S]``."""
        raise NotImplementedError(f"{type(self).__name__} does not implement read")

    def terms(self, stats: FrameStats) -> Tensor:
        """The frames' terms as state rows ``[F, S + 1]``: the weighted values, then the weight."""
        values, weights = self.frame_terms(stats)
        return torch.cat([values, weights.to(values.dtype)[:, None]], dim=1)

    def _check_streams(self) -> None:
        if not self.streams:
            raise ValueError(
                f"{type(self).__name__} does not stream (see its `streams`): describe the last frames with forward"
            )

    def init_state(
        self, num_states: int, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32
    ) -> Tensor:
        """The state of ``num_states`` objects that have seen no frame: zeros ``[num_states, S + 1]``."""
        self._check_streams()
        return torch.zeros(num_states, self.state_dim + 1, device=device, dtype=dtype)

    def update(self, state: Tensor, stats: FrameStats, terms: Tensor | None = None) -> Tensor:
        """The states after one more frame each: row ``k`` of ``state`` absorbs row ``k`` of ``stats``.

        Args:
            state: ``[K, S + 1]``.
            stats: ``K`` rows, e.g. the statistics of one frame's ``K`` objects (`frame_stats` of their graphs).
            terms: ``terms(stats)`` where the caller has them already (a tracker adds one observation to a query
                and to the track it joins, under every setting it tries: `StreamingDescriber.terms`).

        Returns:
            The new states ``[K, S + 1]`` (``state`` is not modified).
        """
        self._check_streams()
        if state.dim() != 2 or state.shape != (len(stats), self.state_dim + 1):
            raise ValueError(
                f"{type(self).__name__}.update: state must be [K={len(stats)}, S + 1={self.state_dim + 1}] for "
                f"{len(stats)} frame rows, got {list(state.shape)}"
            )
        terms = self.terms(stats) if terms is None else terms
        if terms.shape != state.shape:
            raise ValueError(f"{type(self).__name__}.update: terms {list(terms.shape)}, state {list(state.shape)}")
        return state + terms.to(state.dtype)

    def readout(self, state: Tensor) -> Tensor:
        """The descriptors ``[K, out_dim]`` of states ``[K, S + 1]`` (each must have seen a frame)."""
        return self.read(state[:, :-1] / state[:, -1:].clamp(min=1))

    def from_frame_stats(self, stats: FrameStats, sequence: Tensor, num_sequences: int) -> Tensor:
        """`readout` of each sequence's state: the scatter-sum of its frames' terms (`TemporalEncoder`)."""
        return self.readout(scatter(self.terms(stats), sequence, dim=0, dim_size=num_sequences, reduce="sum"))

    def frame_stats(self, feats: NodeFeatures | None, batch: Batch, frame_descriptors: Tensor | None) -> FrameStats:
        """The statistics this encoder reads of every frame of ``batch`` (`frame_stats`)."""
        return frame_stats(
            batch,
            feats if self.uses_node_features else None,
            frame_descriptors if self.uses_frame_descriptors else None,
            keypoints=self.uses_keypoints,
        )

    def forward(self, feats: NodeFeatures | None, batch: Batch, frame_descriptors: Tensor | None = None) -> Tensor:
        """`from_frame_stats` of the batch's frames (`TemporalEncoder.forward`)."""
        self.check_inputs(feats, batch, frame_descriptors)
        stats = self.frame_stats(feats, batch, frame_descriptors)
        return self.from_frame_stats(stats, frame_to_sequence(batch), num_sequences(batch))
