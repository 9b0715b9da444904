"""The two training stages of docs/METHOD.md 2 as LightningModules.

Both take their networks as resolved Hydra configs (plain dicts) and build them inside, so that a checkpoint
carries everything needed to rebuild the model: `SequenceModule.load_from_checkpoint(path)` just works.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
from hydra.utils import instantiate

from ..eval.protocol import NEGATIVES, ProtocolMetric
from ..inference import Describer, encode_sequences
from ..nn.losses import dense_feature_loss, matching_loss, sparse_location_loss
from ..sequence import frame_to_sequence, total_frames
from .frame_cache import FrameFeatureCache, NodeFeatureCache, cached_describer, frame_outputs


def negative_groups(train_negatives: str, video: torch.Tensor) -> torch.Tensor | None:
    """The matching loss's ``groups``: the video labels (the paper: negatives from the same video) or None (every
    other object of the batch, whatever its video)."""
    if train_negatives not in NEGATIVES:
        raise ValueError(f"train_negatives must be one of {NEGATIVES}, got {train_negatives!r}")
    return video if train_negatives == "within_video" else None


class _EvalMixin:
    """Validation: each method's descriptors of the val items go into that method's `ProtocolMetric` (states gathered
    over processes), whose PR-AUC is logged at epoch end: the same number on 1 process and on N.

    The metrics are registered once, in ``__init__`` (`register_val_metrics`: a ``ModuleDict`` keyed by the
    describer's method names), so they move with the module to its device; each is reset after its epoch's number is
    logged. A method that got no items (a crop floor when the features carry no crop embeddings) logs nothing.
    """

    describer: Describer
    negatives: str
    main_method: str
    val_metrics: torch.nn.ModuleDict

    def register_val_metrics(self) -> None:
        """One `ProtocolMetric` per method the describer reports (`Describer.names`), as ``self.val_metrics``."""
        self.val_metrics = torch.nn.ModuleDict({name: ProtocolMetric(self.negatives) for name in self.describer.names})

    def validation_describer(self) -> Describer:
        """The describer of the validation batches (the module's own)."""
        return self.describer

    def validation_step(self, batch, batch_idx: int) -> None:
        for name, d in self.validation_describer()(batch).items():
            self.val_metrics[name].update(d.desc, d.obj, d.video, d.side)

    def on_validation_epoch_end(self) -> None:
        for name, metric in self.val_metrics.items():
            if metric.update_count:
                key = "val/pr_auc" if name == self.main_method else f"val/{name}/pr_auc"
                self.log(key, metric.compute()["pr_auc"], prog_bar=name == self.main_method, batch_size=1)
            metric.reset()


class FrameModule(_EvalMixin, L.LightningModule):
    """Stage 1: the frame model (graph attention encoder + 2D head, or NetVLAD) on single frames.

    Loss: matching loss over the frames of a batch (positives: frames of the same object; negatives: other
    objects of the same video) plus, for models with node features, ``sparse_weight * L_s + dense_weight * L_d``.

    Args:
        frame_model: Config of the stage-1 model (`_target_` ...).
        name: Results name of its single-frame method.
        mean_name: Results name of the mean of its frame descriptors per sequence (``None``: not reported).
        lr: Adam learning rate.
        margin: Matching-loss margin lambda.
        hardest_negative: Keep only each row's hardest negative (the public code) instead of all.
        reduction: ``"mean"`` (the public code) or ``"sum"`` (the paper) over pairs.
        sparse_weight: Weight of the sparse location loss.
        dense_weight: Weight of the dense feature loss.
        delta: The dense feature loss's delta.
        negatives: Evaluation negatives for validation (``"within_video"`` or ``"cross_video"``).
        train_negatives: Negatives of the training loss: ``"within_video"`` (the paper) or ``"cross_video"`` (every
            other object of the batch; a memory across videos needs descriptors that tell scenes apart, and
            single-object videos have no other negatives).
        provenance: How the inputs were made (features and graph configs), kept in the checkpoint so that
            `airobject_pyg.evaluate` rebuilds the same inputs.
    """

    def __init__(
        self,
        frame_model: Any,
        name: str = "2d_baseline",
        mean_name: str | None = "3d_baseline",
        lr: float = 1e-4,
        margin: float = 0.2,
        hardest_negative: bool = True,
        reduction: str = "mean",
        sparse_weight: float = 0.1,
        dense_weight: float = 0.1,
        delta: float = 0.1,
        negatives: str = "within_video",
        train_negatives: str = "within_video",
        provenance: dict | None = None,
    ):
        super().__init__()
        negative_groups(train_negatives, torch.zeros(0))
        self.save_hyperparameters()
        self.frame_model = instantiate(frame_model)
        self.negatives = negatives
        self.main_method = name
        self.describer = Describer(self.frame_model, name, mean_name=mean_name)
        self.register_val_metrics()

    def on_fit_start(self) -> None:
        """Models with a data-dependent start (NetVLAD's centroids) take it from the training data, once.

        It is computed on process 0 (from its share of the training batches) and broadcast: DDP has already made
        the processes' parameters equal when this hook runs, so a start computed on every process from its own
        share would make them train different models.
        """
        initialise = getattr(self.frame_model, "initialise", None)
        if initialise is None:
            return
        if self.trainer.is_global_zero:
            initialise(batch.to(self.device) for batch in self.trainer.datamodule.train_dataloader())
        # CPU copies: a pickled CUDA tensor would be unpickled onto process 0's device on every process.
        state = {k: v.cpu() for k, v in self.frame_model.state_dict().items()}
        self.frame_model.load_state_dict(self.trainer.strategy.broadcast(state, src=0), strict=True)

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        out = self.frame_model(batch)
        seq = frame_to_sequence(batch)
        hp = self.hparams
        loss_m = matching_loss(
            out.descriptors,
            batch.obj[seq],
            margin=hp.margin,
            reduction=hp.reduction,
            hardest_negative=hp.hardest_negative,
            groups=negative_groups(hp.train_negatives, batch.video[seq]),
        )
        loss = loss_m
        bs = batch.num_graphs
        if out.nodes is not None:
            frames = total_frames(batch)
            loss_s = sparse_location_loss(out.nodes.x_l, batch.frame, frames)
            loss_d = dense_feature_loss(out.nodes.x_l, batch.frame, frames, delta=hp.delta)
            loss = loss + hp.sparse_weight * loss_s + hp.dense_weight * loss_d
            self.log("train/sparse_loss", loss_s, batch_size=bs)
            self.log("train/dense_loss", loss_d, batch_size=bs)
        self.log("train/matching_loss", loss_m, batch_size=bs)
        self.log("train/loss", loss, prog_bar=True, batch_size=bs)
        return loss

    def configure_optimizers(self):
        return torch.optim.Adam(self.frame_model.parameters(), lr=self.hparams.lr)


class SequenceModule(_EvalMixin, L.LightningModule):
    """Stage 2: a temporal encoder on object sequences over the frozen stage-1 model, with the matching loss.

    The stage-1 model is frozen for good: no gradients, and kept in eval mode (BatchNorm statistics included)
    even while this module trains.

    Args:
        frame_model: Config of the stage-1 model (its weights come from `load_frame_model` or the checkpoint).
        temporal: Config of the temporal encoder.
        name: Results name of the sequence method.
        frame_name: Results name of the stage-1 model's single-frame method (reported beside).
        mean_name: Results name of the mean of frame descriptors (the 3D baseline), ``None`` to skip.
        lr, margin, hardest_negative, reduction, negatives, train_negatives, provenance: As for `FrameModule`.
        cached_features: Train from the frozen frame model's outputs, computed once for every training frame at the
            start of fitting (the same loss and gradients, without running the graph encoder at every step), and
            validate from the outputs for every validation frame, computed once (`validation_describer`). Both are
            kept on disk for the next run over the same frame model (`frame_cache.load_or_build`). Per-frame
            statistics (`FrameFeatureCache`) for encoders with ``supports_frame_sums`` (TCN, SLP, 3D baseline,
            SeqNet, the concatenation of SLP and SeqNet); every node's features in float16 (`NodeFeatureCache`) for
            the others (attention TCN, temporal GAT, unique features).
    """

    def __init__(
        self,
        frame_model: Any,
        temporal: Any,
        name: str = "airobject",
        frame_name: str = "2d_baseline",
        mean_name: str | None = "3d_baseline",
        lr: float = 1e-4,
        margin: float = 0.2,
        hardest_negative: bool = True,
        reduction: str = "mean",
        negatives: str = "within_video",
        train_negatives: str = "within_video",
        provenance: dict | None = None,
        cached_features: bool = False,
    ):
        super().__init__()
        negative_groups(train_negatives, torch.zeros(0))
        self.save_hyperparameters()
        self.frame_model = instantiate(frame_model)
        self.frame_model.requires_grad_(False)
        self.frame_model.eval()
        self.temporal = instantiate(temporal)
        self.frame_cache: FrameFeatureCache | NodeFeatureCache | None = None
        self._val_describer: tuple[list, Describer] | None = None  # (the val tracks, their describer)
        self.negatives = negatives
        self.main_method = name
        self.describer = Describer(self.frame_model, frame_name, self.temporal, name, mean_name=mean_name)
        self.register_val_metrics()

    def load_frame_model(self, state_dict: dict[str, torch.Tensor]) -> None:
        """Take the stage-1 weights (strict: a checkpoint of another config fails here, with the keys)."""
        self.frame_model.load_state_dict(state_dict, strict=True)

    def init_temporal_from_frame_head(self) -> bool:
        """Start the temporal encoder from the trained 2D head, where it can (`TemporalEncoder.init_from_head`).

        The pooled TCN is ``normalize(W mean(x_s) + b)`` and the 2D head ``normalize(W' sum_frame(x_s) + b')``: with
        ``W = W'`` and ``b = 0`` the untrained stage 2 is a node-weighted 3D baseline (with ``normalize_frames`` and
        ``b = b'``, the 3D baseline itself), so training starts from there. Returns whether the encoder took the
        head's weights.
        """
        head = getattr(self.frame_model, "head", None)
        init = getattr(self.temporal, "init_from_head", None)
        return head is not None and init is not None and init(head)

    def train(self, mode: bool = True) -> SequenceModule:
        super().train(mode)
        self.frame_model.eval()
        return self

    @property
    def trainable(self) -> bool:
        """Whether the temporal encoder has parameters to train (the 3D baseline has none)."""
        return any(p.requires_grad for p in self.temporal.parameters())

    def on_fit_start(self) -> None:
        if self.hparams.cached_features:
            datamodule = self.trainer.datamodule
            tracks = datamodule.load_tracks("train")
            self.frame_cache = frame_outputs(
                self.frame_model, self.temporal, tracks, datamodule.frame_cache_dir, device=self.device
            )

    def validation_describer(self) -> Describer:
        """With ``cached_features``, the describer over the frame model's outputs for the validation tracks, computed
        (or read from the frame cache on disk) once: every validation pass of the stage re-runs only the temporal
        encoder, whose descriptors are the same as from the frame model (`cached_describer`)."""
        if not self.hparams.cached_features:
            return self.describer
        datamodule = self.trainer.datamodule
        tracks = datamodule.load_tracks("val")
        if self._val_describer is None or self._val_describer[0] is not tracks:  # another datamodule's split
            describer = cached_describer(self.describer, tracks, datamodule.frame_cache_dir, self.device)
            self._val_describer = (tracks, describer)
        return self._val_describer[1]

    def forward(self, batch) -> torch.Tensor:
        with torch.no_grad():
            out = self.frame_model(batch)
        return encode_sequences(self.temporal, out.nodes, out.descriptors, batch)

    def cached_forward(self, batch) -> torch.Tensor:
        """`forward` from the frame cache: the rows of the batch's frames (``batch.frame_key``)."""
        if isinstance(self.frame_cache, FrameFeatureCache):
            stats = self.frame_cache.stats(batch.frame_key)
            return self.temporal.from_frame_stats(stats, frame_to_sequence(batch), batch.num_graphs)
        return encode_sequences(self.temporal, *self.frame_cache.outputs(batch.frame_key), batch)

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        hp = self.hparams
        loss = matching_loss(
            self.cached_forward(batch) if self.frame_cache is not None else self(batch),
            batch.obj,
            margin=hp.margin,
            reduction=hp.reduction,
            hardest_negative=hp.hardest_negative,
            groups=negative_groups(hp.train_negatives, batch.video),
        )
        self.log("train/loss", loss, prog_bar=True, batch_size=batch.num_graphs)
        return loss

    def configure_optimizers(self):
        return torch.optim.Adam([p for p in self.temporal.parameters() if p.requires_grad], lr=self.hparams.lr)
