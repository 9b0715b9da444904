"""Baselines on the raw keypoint descriptors: NetVLAD, SeqNet, and local feature matching (paper section 4.4)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.nn.utils.rnn import pad_sequence
from torch_geometric.data import Batch
from torch_geometric.utils import scatter, to_dense_batch

from airobject_pyg.sequence import total_frames


def kmeans(x: Tensor, k: int, iters: int = 20, seed: int = 0) -> Tensor:
    """Lloyd's k-means from a k-means++ start, deterministic by ``seed``; an emptied cluster keeps its centroid.

    Args:
        x: Points ``[M, D]``, ``M >= k``.
        k: Number of clusters.
        iters: Most Lloyd iterations (it stops early once the assignment no longer changes).
        seed: Seed of the k-means++ draws.

    Returns:
        Centroids ``[k, D]``.
    """
    if x.dim() != 2:
        raise ValueError(f"kmeans: x must be [M, D], got {list(x.shape)}")
    if k < 1 or x.size(0) < k:
        raise ValueError(f"kmeans: needs 1 <= k <= M points, got k={k} and M={x.size(0)}")
    generator = torch.Generator().manual_seed(seed)
    chosen = [int(torch.randint(x.size(0), (1,), generator=generator))]
    nearest = (x - x[chosen[0]]).pow(2).sum(dim=1)
    for _ in range(1, k):
        weight = nearest.double().cpu()
        weight = weight if float(weight.sum()) > 0 else torch.ones_like(weight)
        chosen.append(int(torch.multinomial(weight, 1, generator=generator)))
        nearest = torch.minimum(nearest, (x - x[chosen[-1]]).pow(2).sum(dim=1))
    centroids = x[chosen].clone()
    assign = None
    for _ in range(iters):
        new_assign = torch.cdist(x, centroids).argmin(dim=1)
        if assign is not None and torch.equal(new_assign, assign):
            break
        assign = new_assign
        sums = scatter(x, assign, dim=0, dim_size=k, reduce="sum")
        counts = torch.bincount(assign, minlength=k).unsqueeze(1)
        centroids = torch.where(counts > 0, sums / counts.clamp(min=1), centroids)
    return centroids


class NetVLAD(nn.Module):
    """NetVLAD (Arandjelovic et al. 2016) over the keypoint descriptors of every frame of a batch.

    Per frame: soft assignment ``a_ik = softmax_k(w_k . x_i + b_k)`` (the paper's 1x1 conv, here a Linear),
    residual sums ``V_k = sum_i a_ik (x_i - c_k) = sum_i a_ik x_i - (sum_i a_ik) c_k``, intra-normalisation of each
    ``V_k``, flattening, L2. All frames go in one pass: the ``sum_i a_ik x_i`` are one batched matmul of the
    frames padded by ``to_dense_batch`` (``F x K x max-nodes x D`` work, no ``N x K x D`` residual tensor), the
    ``sum_i a_ik`` a scatter. With ``init_from`` the assignment starts as ``w_k = 2 alpha c_k``,
    ``b_k = -alpha ||c_k||^2``, i.e. ``softmax_k(-alpha ||x_i - c_k||^2)`` (the authors' code, after Nanne's
    pytorch-NetVLAD, used ``-alpha ||c_k||`` for the bias, which is not that expansion).

    Args:
        d_p: Keypoint descriptor width ``D_p``.
        num_clusters: Number of clusters ``K`` (32 in the paper, so ``K * D_p = 8192`` for SuperPoint).
        alpha: Sharpness of the initial soft assignment.
        normalize_input: L2-normalise each descriptor first (the authors fed unit SuperPoint descriptors; SIFT's
            are not unit, ORB+TEBLID's are +-1).

    Shapes:
        - x: ``[N, D_p]`` (``batch.x``); output: ``[F, K * D_p]``, unit rows (zero for a frame with no nodes).
    """

    def __init__(self, d_p: int, num_clusters: int = 32, alpha: float = 100.0, normalize_input: bool = True) -> None:
        super().__init__()
        if d_p < 1 or num_clusters < 1:
            raise ValueError(f"NetVLAD: d_p and num_clusters must be >= 1, got d_p={d_p}, num_clusters={num_clusters}")
        self.d_p = d_p
        self.num_clusters = num_clusters
        self.alpha = alpha
        self.normalize_input = normalize_input
        self.out_dim = num_clusters * d_p
        self.assign = nn.Linear(d_p, num_clusters)
        self.centroids = nn.Parameter(torch.empty(num_clusters, d_p))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Random unit centroids (uniform on the sphere) and the matching soft assignment."""
        self.set_centroids(F.normalize(torch.randn(self.num_clusters, self.d_p), dim=1))

    @torch.no_grad()
    def set_centroids(self, centroids: Tensor) -> None:
        """Set ``c_k`` and the soft assignment ``softmax_k(-alpha ||x - c_k||^2)`` that goes with them.

        Args:
            centroids: ``[K, D_p]``.
        """
        if centroids.shape != self.centroids.shape:
            raise ValueError(f"NetVLAD: centroids must be {list(self.centroids.shape)}, got {list(centroids.shape)}")
        centroids = centroids.to(self.centroids)
        self.centroids.copy_(centroids)
        self.assign.weight.copy_(2.0 * self.alpha * centroids)
        self.assign.bias.copy_(-self.alpha * centroids.pow(2).sum(dim=1))

    def init_from(self, descriptors: Tensor, iters: int = 20, seed: int = 0) -> NetVLAD:
        """Initialise the centroids by k-means on a sample of keypoint descriptors (deterministic by ``seed``).

        Args:
            descriptors: Sample ``[M, D_p]``, ``M >= num_clusters``.
            iters: Most k-means iterations.
            seed: Seed of the k-means start.

        Returns:
            The module itself.
        """
        if descriptors.dim() != 2 or descriptors.size(1) != self.d_p:
            raise ValueError(f"NetVLAD.init_from: descriptors must be [M, {self.d_p}], got {list(descriptors.shape)}")
        sample = descriptors.detach().to(self.centroids)
        if self.normalize_input:
            sample = F.normalize(sample, dim=1)
        self.set_centroids(kmeans(sample, self.num_clusters, iters=iters, seed=seed))
        return self

    def forward(self, x: Tensor, batch: Batch) -> Tensor:
        """One NetVLAD descriptor per frame of ``batch``.

        Args:
            x: Keypoint descriptors of the batch's nodes (``batch.x``).
            batch: A `Batch` of `ObjectSequence` objects (its ``frame`` is sorted, as `collate` makes it).

        Returns:
            ``[F, K * D_p]`` unit descriptors.
        """
        if x.dim() != 2 or x.size(1) != self.d_p:
            raise ValueError(f"NetVLAD: x must be [N, {self.d_p}], got {list(x.shape)}")
        frame = getattr(batch, "frame", None)
        if frame is None or frame.numel() != x.size(0):
            raise ValueError(f"NetVLAD: batch.frame must give the frame of each of the {x.size(0)} rows of x")
        if frame.numel() > 1 and bool((frame[1:] < frame[:-1]).any()):
            raise ValueError("NetVLAD: batch.frame must be sorted (nodes grouped frame by frame, as collate gives)")
        frames = total_frames(batch)
        if self.normalize_input:
            x = F.normalize(x, dim=1)
        soft = torch.softmax(self.assign(x), dim=1)
        dense_x, _ = to_dense_batch(x, frame, batch_size=frames)
        dense_a, _ = to_dense_batch(soft, frame, batch_size=frames)
        weighted = torch.bmm(dense_a.transpose(1, 2), dense_x)
        mass = scatter(soft, frame, dim=0, dim_size=frames, reduce="sum")
        vlad = weighted - mass.unsqueeze(2) * self.centroids.unsqueeze(0)
        vlad = F.normalize(vlad, dim=2)
        return F.normalize(vlad.flatten(1), dim=1)


class SeqNet(nn.Module):
    """SeqNet (Garg & Milford 2021): a Conv1d over time on per-frame descriptors, mean over time, L2.

    The convolution has no padding, as in SeqNet: a sequence of ``T`` frames gives ``T - kernel + 1`` outputs, so
    every sequence needs at least ``kernel`` frames. Vectorised over sequences of different lengths: output ``t``
    of a sequence is ``b + sum_j W_j x_{t+j}``, one matmul per filter tap on the valid start frames.

    Args:
        in_dim: Width of the frame descriptors.
        out_dim: Output width (4096 in the paper).
        kernel: Temporal filter length (1 in the paper, to support any sequence length).

    Shapes:
        - x: ``[F, in_dim]``, frames grouped sequence by sequence; num_frames: ``[B]``.
        - output: ``[B, out_dim]``, unit rows.
    """

    def __init__(self, in_dim: int, out_dim: int = 4096, kernel: int = 1) -> None:
        super().__init__()
        if kernel < 1:
            raise ValueError(f"SeqNet: kernel must be >= 1, got {kernel}")
        self.in_dim = in_dim
        self.out_dim = out_dim
        self.kernel = kernel
        self.conv = nn.Conv1d(in_dim, out_dim, kernel_size=kernel)

    def reset_parameters(self) -> None:
        """Re-initialise the convolution."""
        self.conv.reset_parameters()

    def forward(self, x: Tensor, num_frames: Tensor) -> Tensor:
        """One SeqNet descriptor per sequence.

        Args:
            x: Per-frame descriptors, the frames of sequence 0 first, then those of sequence 1, and so on.
            num_frames: Frame count of every sequence.

        Returns:
            ``[B, out_dim]`` unit descriptors.
        """
        num_frames = torch.as_tensor(num_frames, device=x.device).view(-1)
        if x.dim() != 2 or x.size(1) != self.in_dim or x.size(0) != int(num_frames.sum()):
            raise ValueError(
                f"SeqNet: x must be [F={int(num_frames.sum())} (sum of num_frames), {self.in_dim}], got {list(x.shape)}"
            )
        if num_frames.numel() and int(num_frames.min()) < self.kernel:
            raise ValueError(
                f"SeqNet: every sequence needs at least kernel={self.kernel} frames, the shortest has "
                f"{int(num_frames.min())}"
            )
        batch_size = num_frames.numel()
        sequence = torch.repeat_interleave(torch.arange(batch_size, device=x.device), num_frames)
        start = torch.cumsum(num_frames, 0) - num_frames
        position = torch.arange(x.size(0), device=x.device) - start[sequence]
        first = torch.nonzero(position <= num_frames[sequence] - self.kernel).view(-1)
        out = self.conv.bias + sum(F.linear(x[first + j], self.conv.weight[:, :, j]) for j in range(self.kernel))
        mean = scatter(out, sequence[first], dim=0, dim_size=batch_size, reduce="mean")
        return F.normalize(mean, dim=1)


def _pad(descs: list[Tensor], name: str, dim: int | None) -> tuple[Tensor, Tensor, int]:
    """Check and L2-normalise a list of ``[n_i, D]`` sets; pad them to ``[len, max n, D]`` with a mask."""
    for i, d in enumerate(descs):
        if d.dim() != 2 or (dim is not None and d.size(1) != dim):
            want = f"[n, {dim}]" if dim is not None else "[n, D]"
            raise ValueError(f"local_matching_scores: {name}[{i}] must be {want}, got {list(d.shape)}")
        dim = d.size(1)
    padded = pad_sequence([F.normalize(d, dim=1) for d in descs], batch_first=True)
    counts = torch.tensor([d.size(0) for d in descs], device=padded.device)
    mask = torch.arange(padded.size(1), device=padded.device).unsqueeze(0) < counts.unsqueeze(1)
    return padded, mask, dim


def local_matching_scores(
    query_descs: list[Tensor], ref_descs: list[Tensor], ratio: float | None = None, max_elements: int = 1 << 24
) -> Tensor:
    """Local feature matching score of every query set against every reference set (the "inlier ratio").

    Descriptors are L2-normalised and compared by cosine (for unit vectors the L2 nearest neighbour is the same;
    for +-1 binary descriptors the cosine ranks like the Hamming distance). A match is a mutual nearest
    neighbour pair ``(i, j)``: ``j`` is the nearest reference descriptor to query descriptor ``i`` and ``i`` the
    nearest query descriptor to ``j``. With ``ratio`` a match must also pass Lowe's test on the query side,
    ``||q_i - r_j|| < ratio * ||q_i - r_j'||`` with ``j'`` the second nearest (a set with one descriptor passes).
    The score is ``#matches / min(n_q, n_r)``, in [0, 1]; it is 0 when either set is empty. Ties in a nearest
    neighbour go to the lowest index.

    All pairs go through padded batched matmuls, queries taken in chunks so that one chunk's similarity tensor
    holds at most ``max_elements`` numbers.

    Args:
        query_descs: ``Q`` descriptor sets ``[n_q, D]`` (e.g. one per query object or frame).
        ref_descs: ``R`` descriptor sets ``[n_r, D]``.
        ratio: Lowe ratio threshold in (0, 1], or None for no ratio test.
        max_elements: Memory bound of one chunk.

    Returns:
        Scores ``[Q, R]``.
    """
    if ratio is not None and not 0.0 < ratio <= 1.0:
        raise ValueError(f"local_matching_scores: ratio must be in (0, 1] or None, got {ratio}")
    if not query_descs or not ref_descs:
        return torch.zeros(len(query_descs), len(ref_descs))
    query, query_mask, dim = _pad(list(query_descs), "query_descs", None)
    ref, ref_mask, _ = _pad(list(ref_descs), "ref_descs", dim)
    ref = ref.to(query)
    ref_mask = ref_mask.to(query.device)
    num_q, max_q = query_mask.shape
    num_r, max_r = ref_mask.shape
    if max_q == 0 or max_r == 0:
        return torch.zeros(num_q, num_r, dtype=query.dtype, device=query.device)
    chunk = max(1, max_elements // max(1, num_r * max_q * max_r))
    scores = []
    for lo in range(0, num_q, chunk):
        q = query[lo : lo + chunk]
        not_pair = ~(query_mask[lo : lo + chunk, None, :, None] & ref_mask[None, :, None, :])
        sim = torch.einsum("aid,bjd->abij", q, ref).masked_fill(not_pair, float("-inf"))
        nearest_ref = sim.argmax(dim=3)
        nearest_query = sim.argmax(dim=2)
        back = nearest_query.gather(2, nearest_ref)
        match = (back == torch.arange(max_q, device=q.device)) & query_mask[lo : lo + chunk, None, :]
        match &= ref_mask.any(dim=1)[None, :, None]
        if ratio is not None and max_r > 1:
            top = sim.topk(2, dim=3).values
            dist = torch.sqrt(torch.clamp(2.0 - 2.0 * top, min=0.0))
            match &= (dist[..., 0] < ratio * dist[..., 1]) | torch.isinf(top[..., 1])
        scores.append(match.sum(dim=2).to(query.dtype))
    counts = torch.minimum(query_mask.sum(dim=1)[:, None], ref_mask.sum(dim=1)[None, :]).to(query.dtype)
    return torch.cat(scores) / counts.clamp(min=1)
