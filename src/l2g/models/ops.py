"""Torch-native point-cloud operators (no torch-geometric, no compiled extensions).

All functions are batched: point sets are ``(B, N, 3)`` (or ``(B, N, C)`` for
features) tensors on any device, and indices are ``torch.long``.  Nothing here
needs gradients through indices; :func:`gather`, :func:`neighbour_max`,
:func:`neighbour_mean` and :func:`three_nn_interpolate` are differentiable with
respect to the features (and distances).

* :func:`knn` -- k nearest neighbours, squared distances sorted ascending.  Brute
  force (matrix product + topk) processes the query points in chunks so that a
  20000 x 20000 search never builds the whole distance matrix; on CPU, 3-d clouds
  use scipy's KD-tree instead (3x to 30x faster; the same neighbours up to ties).
* :func:`farthest_point_sample` -- iterative farthest point sampling.  The default
  start (the point farthest from the centroid) does not depend on the order of the
  points, so the sample is a function of the set, not of its ordering.
* :func:`ball_query` -- PointNet++ ball query: the first ``nsample`` points (in index
  order) within ``radius`` of each centre, padded by repeating the first one.
* :func:`gather` -- ``points[b, idx[b, ...]]`` for every batch element.
* :func:`neighbour_max` -- ``gather(x, idx).amax(2)`` without the gathered tensor
  (EdgeConv's aggregation; a max-reducing sparse product on CPU).
* :func:`mean_operator` / :func:`neighbour_mean` -- ``gather(x, idx).mean(2)`` as a
  sparse matrix product (one operator per graph, reused by every layer on it).
* :func:`neighbour_bilinear` -- ``a[b, i, j] @ u[b, idx[b, i, j]]`` per edge, a row
  vector of each edge times a matrix of its neighbour, without the gathered
  (B, M, k, P, Q) tensor (GPDNet's edge operators applied to the neighbours).
* :func:`three_nn_interpolate` -- PointNet++ inverse-distance interpolation from the
  3 nearest known points.
* :func:`canonical_order` -- a permutation that sorts points by a hash of their
  coordinates' bit patterns; running an order-dependent operator (ball query) on the
  canonically ordered cloud makes it independent of the input order.
"""
from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
import torch

__all__ = [
    "square_distance",
    "knn",
    "farthest_point_sample",
    "ball_query",
    "gather",
    "neighbour_max",
    "MeanOperator",
    "mean_operator",
    "neighbour_mean",
    "neighbour_bilinear",
    "three_nn_interpolate",
    "canonical_order",
]

# Largest number of distance-matrix entries built at once by the brute-force knn
# (2**25 float32 = 128 MiB).
MAX_PAIRWISE = 2**25


def _check_points(name: str, x: torch.Tensor, dims: int | None = 3) -> None:
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() != 3 or (dims is not None and x.shape[-1] != dims):
        want = f"(B, N, {dims})" if dims is not None else "(B, N, C)"
        raise ValueError(f"{name} must have shape {want}, got {tuple(x.shape)}")


def square_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean distances ``(B, M, N)`` between ``a (B, M, C)`` and ``b (B, N, C)``.

    Computed as ``|a|^2 - 2 a.b + |b|^2`` with one batched matrix product and clamped
    at zero (the expansion can round to tiny negatives).
    """
    an = (a * a).sum(-1, keepdim=True)  # (B, M, 1)
    bn = (b * b).sum(-1).unsqueeze(1)  # (B, 1, N)
    d = torch.baddbmm(bn, a, b.transpose(1, 2), alpha=-2.0)
    return (d + an).clamp_min_(0.0)


def _knn_kdtree(query: torch.Tensor, points: torch.Tensor, k: int):
    """kNN (dist2, idx), each (B, M, k), with scipy's cKDTree (CPU, low dimension)."""
    from scipy.spatial import cKDTree

    if query.device.type != "cpu" or points.device.type != "cpu":
        raise ValueError("knn: method 'kdtree' needs CPU tensors")
    dists, idxs = [], []
    for q, p in zip(query.detach().double().numpy(), points.detach().double().numpy()):
        d, i = cKDTree(p).query(q, k)
        dists.append(np.asarray(d).reshape(len(q), k) ** 2)
        idxs.append(np.asarray(i).reshape(len(q), k))
    dist2 = torch.from_numpy(np.stack(dists)).to(query.dtype)
    return dist2, torch.from_numpy(np.stack(idxs)).long()


def _knn_brute(query: torch.Tensor, points: torch.Tensor, k: int,
               chunk_size: int):
    """kNN (dist2, idx) from matrix-product distances, in chunks of query rows.

    Rows are ranked by ``|p|^2 - 2 q.p`` (|q|^2 is constant along a row, added to
    the k selected values only).
    """
    pn = (points * points).sum(-1).unsqueeze(1)  # (B, 1, N)
    qn = (query * query).sum(-1, keepdim=True)  # (B, M, 1)
    vals, idxs = [], []
    for s in range(0, query.shape[1], chunk_size):
        q = query[:, s:s + chunk_size]
        score = torch.baddbmm(pn, q, points.transpose(1, 2), alpha=-2.0)
        v, i = score.topk(k, dim=-1, largest=False, sorted=True)
        vals.append(v)
        idxs.append(i)
    dist2 = (torch.cat(vals, 1) + qn).clamp_min_(0.0)
    return dist2, torch.cat(idxs, 1)


def knn(query: torch.Tensor, points: torch.Tensor, k: int, chunk_size: int | None = None,
        exact: bool = True, method: str = "auto") -> tuple[torch.Tensor, torch.Tensor]:
    """The ``k`` nearest ``points`` of every ``query`` point.

    Args:
        query: ``(B, M, C)``; points: ``(B, N, C)`` (any C, usually 3).
        k: number of neighbours, ``1 <= k <= N``.  A query point that is also in
            ``points`` is its own first neighbour (distance 0).
        chunk_size: query rows per distance block for the brute-force search;
            default keeps each block under ``MAX_PAIRWISE`` entries.
        exact: recompute the returned distances directly as ``|q - p|^2``
            (differentiable with respect to both inputs) and re-sort; with False the
            distances come from the search (matrix-product expansion, about 1e-7
            absolute error, no gradient).  Pass False when only indices matter.
        method: ``"brute"`` (matrix product + topk, any device), ``"kdtree"``
            (scipy cKDTree, CPU only) or ``"auto"``: the KD-tree for CPU clouds of
            dimension <= 3 with at least 256 points (3x to 30x faster there),
            brute force otherwise.
    Returns:
        ``(dist2, idx)``, both ``(B, M, k)``, sorted by ascending squared distance.
    """
    _check_points("query", query, dims=None)
    _check_points("points", points, dims=None)
    B, M, C = query.shape
    if points.shape[0] != B or points.shape[2] != C:
        raise ValueError(f"knn: query {tuple(query.shape)} and points {tuple(points.shape)} "
                         "disagree in batch size or channels")
    N = points.shape[1]
    if not 1 <= k <= N:
        raise ValueError(f"knn: k must be in [1, {N}] (number of points), got {k}")
    if method == "auto":
        cpu = query.device.type == "cpu" and points.device.type == "cpu"
        method = "kdtree" if cpu and C <= 3 and N >= 256 else "brute"
    with torch.no_grad():
        if method == "kdtree":
            dist2, idx = _knn_kdtree(query, points, k)
        elif method == "brute":
            if chunk_size is None:
                chunk_size = max(1, MAX_PAIRWISE // max(1, B * N))
            dist2, idx = _knn_brute(query, points, k, chunk_size)
        else:
            raise ValueError(f"knn: unknown method {method!r} (auto, brute, kdtree)")
    if exact:
        dist2 = ((gather(points, idx) - query.unsqueeze(2)) ** 2).sum(-1)
        dist2, order = dist2.sort(dim=-1, stable=True)
        idx = idx.gather(-1, order)
    return dist2, idx


def _flat_index(idx: torch.Tensor, n: int) -> torch.Tensor:
    """Indices into the (B * n, ...) flattening of a batch: idx[b] + b * n."""
    offset = torch.arange(idx.shape[0], device=idx.device) * n
    return idx + offset.view(-1, *([1] * (idx.dim() - 1)))


def gather(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``out[b, ...] = points[b, idx[b, ...]]``: ``(B, N, C)`` and ``(B, ...)`` -> ``(B, ..., C)``.

    Implemented as one row ``index_select`` on the flattened batch (several times
    faster on CPU than ``torch.gather`` with an expanded index).
    """
    if points.dim() != 3:
        raise ValueError(f"gather: points must be (B, N, C), got {tuple(points.shape)}")
    if idx.shape[0] != points.shape[0]:
        raise ValueError(f"gather: batch sizes differ ({points.shape[0]} vs {idx.shape[0]})")
    B, N, C = points.shape
    flat = _flat_index(idx, N).reshape(-1)
    return points.reshape(B * N, C).index_select(0, flat).reshape(*idx.shape, C)


class _NeighbourMax(torch.autograd.Function):
    """max over j of x[b, idx[b, i, j]] per channel, without the (B, M, k, C) tensor."""

    @staticmethod
    def forward(ctx, x, idx):
        B, N, C = x.shape
        flat_x = x.reshape(B * N, C)
        cols = _flat_index(idx, N).reshape(-1, idx.shape[-1]).t().contiguous()  # (k, B*M)
        best = flat_x.index_select(0, cols[0])
        track = ctx.needs_input_grad[0]
        if track:
            winner = cols[0].unsqueeze(1).expand_as(best).contiguous()
            better = torch.empty_like(best, dtype=torch.bool)
        for j in range(1, cols.shape[0]):
            cand = flat_x.index_select(0, cols[j])
            if track:
                torch.gt(cand, best, out=better)
                torch.where(better, cols[j].unsqueeze(1), winner, out=winner)
            torch.maximum(best, cand, out=best)
        if track:
            ctx.save_for_backward(winner)
            ctx.rows = B * N
        return best.reshape(*idx.shape[:-1], C)

    @staticmethod
    def backward(ctx, grad):
        (winner,) = ctx.saved_tensors
        C = grad.shape[-1]
        g = grad.reshape(-1, C)
        out = g.new_zeros(ctx.rows, C).scatter_add_(0, winner, g)
        B = grad.shape[0]
        return out.reshape(B, -1, C), None


_CSR_NOTICE = "Sparse CSR tensor support is in beta state"
_csr_notice_consumed = False


def _csr(crow: torch.Tensor, cols: torch.Tensor, values: torch.Tensor, size: tuple) -> torch.Tensor:
    """``torch.sparse_csr_tensor`` without its one-time "beta" notice (we use only its matmul)."""
    global _csr_notice_consumed
    if _csr_notice_consumed:
        return torch.sparse_csr_tensor(crow, cols, values, size, check_invariants=False)
    with warnings.catch_warnings():  # torch warns once per process: silence that one time
        warnings.filterwarnings("ignore", message=_CSR_NOTICE)
        out = torch.sparse_csr_tensor(crow, cols, values, size, check_invariants=False)
    _csr_notice_consumed = True
    return out


def _row_operator(idx: torch.Tensor, n: int, value: float,
                  dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Sparse CSR ``(B*M, B*n)`` matrix with ``value`` at (b*M + i, b*n + idx[b, i, j]).

    Every row has k entries, so the row pointers are 0, k, 2k, ...; the columns of a
    row are sorted, as CSR expects.
    """
    B, M, k = idx.shape
    cols = _flat_index(idx, n).reshape(B * M, k).sort(-1).values.reshape(-1)
    crow = torch.arange(0, B * M * k + 1, k, device=idx.device)
    values = torch.full((B * M * k,), value, dtype=dtype, device=idx.device)
    return _csr(crow, cols, values, (B * M, B * n))


def neighbour_max(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``out[b, i, c] = max_j x[b, idx[b, i, j], c]``: ``(B, N, C)``, ``(B, M, k)`` -> ``(B, M, C)``.

    Equal to ``gather(x, idx).amax(2)``, without the (B, M, k, C) tensor.  On CPU it is
    a sparse product with max as its reduction (``torch.sparse.mm(..., reduce="amax")``,
    3-4x faster than a loop over the neighbours, and its backward too); elsewhere, where
    that reduction is not implemented, a loop over the k neighbours whose backward pass
    sends each output's gradient to the neighbour that won the max (the first one on ties).
    """
    if x.dim() != 3 or idx.dim() != 3 or idx.shape[0] != x.shape[0]:
        raise ValueError(f"neighbour_max: need x (B, N, C) and idx (B, M, k), got "
                         f"{tuple(x.shape)} and {tuple(idx.shape)}")
    if x.device.type != "cpu":
        return _NeighbourMax.apply(x, idx)
    B, N, C = x.shape
    ones = _row_operator(idx, N, 1.0, x.dtype)
    return torch.sparse.mm(ones, x.reshape(B * N, C), reduce="amax").reshape(*idx.shape[:-1], C)


class MeanOperator(NamedTuple):
    """A graph's neighbour-mean matrix A (sparse CSR), its transpose (CSR, or None) and its shape (B, M, n)."""

    matrix: torch.Tensor
    transpose: torch.Tensor | None
    shape: tuple[int, int, int]


def mean_operator(idx: torch.Tensor, n: int, dtype: torch.dtype = torch.float32) -> MeanOperator:
    """Sparse ``(B*M, B*n)`` matrix A with ``(A @ x.reshape(B*n, C))[b*M + i] = mean_j x[b, idx[b, i, j]]``.

    ``idx (B, M, k)`` indexes ``n`` points per cloud; ``dtype`` is that of the features
    it will average.  Build it once per graph and pass it to :func:`neighbour_mean`
    for every layer on that graph: the sparse product is several times faster than
    gathering the (B, M, k, C) neighbour tensor.  Its backward is a product with A^T,
    built here once as CSR too (torch would otherwise transpose A in every backward
    pass), only when gradients are enabled.
    """
    if idx.dim() != 3 or idx.shape[-1] < 1:
        raise ValueError(f"mean_operator: idx must be (B, M, k) with k >= 1, got {tuple(idx.shape)}")
    B, M, k = idx.shape
    if idx.numel() and not 0 <= int(idx.min()) <= int(idx.max()) < n:
        raise ValueError(f"mean_operator: indices must lie in [0, {n}), got [{int(idx.min())}, {int(idx.max())}]")
    matrix = _row_operator(idx, n, 1.0 / k, dtype)
    transpose = None
    if torch.is_grad_enabled():
        cols = _flat_index(idx, n).reshape(-1)
        order = torch.argsort(cols, stable=True)              # entries of A^T, row by row
        t_cols = torch.arange(B * M, device=idx.device).repeat_interleave(k)[order]
        t_crow = torch.zeros(B * n + 1, dtype=torch.long, device=idx.device)
        t_crow[1:] = torch.bincount(cols, minlength=B * n).cumsum(0)
        transpose = _csr(t_crow, t_cols, matrix.values().clone(), (B * n, B * M))
    return MeanOperator(matrix, transpose, (B, M, n))


class _SparseMean(torch.autograd.Function):
    """``A @ x`` with the backward ``A^T @ grad`` on the prebuilt transpose."""

    @staticmethod
    def forward(ctx, x, matrix, transpose):
        ctx.transpose = transpose
        return torch.sparse.mm(matrix, x)

    @staticmethod
    def backward(ctx, grad):
        return torch.sparse.mm(ctx.transpose, grad.contiguous()), None, None


def neighbour_mean(x: torch.Tensor, operator: MeanOperator) -> torch.Tensor:
    """``gather(x, idx).mean(2)`` for ``x (B, N, C)``, with ``operator = mean_operator(idx, N, x.dtype)``."""
    B, M, n = operator.shape
    if x.dim() != 3 or tuple(x.shape[:2]) != (B, n):
        raise ValueError(f"neighbour_mean: operator is for (B, N) = ({B}, {n}), x is {tuple(x.shape)}")
    matrix, transpose = operator.matrix, operator.transpose
    if matrix.dtype != x.dtype:
        matrix = matrix.to(x.dtype)
        transpose = None if transpose is None else transpose.to(x.dtype)
    flat = x.reshape(B * n, x.shape[-1])
    if transpose is None:          # built without gradients: torch's own (slower) backward
        out = torch.sparse.mm(matrix, flat)
    else:
        out = _SparseMean.apply(flat, matrix, transpose)
    return out.reshape(B, M, -1)


class _NeighbourBilinear(torch.autograd.Function):
    """out[b, i, j] = a[b, i, j] @ u[b, idx[b, i, j]], one neighbour slot j at a time."""

    @staticmethod
    def forward(ctx, a, u, idx):
        B, M, k, P = a.shape
        N, Q = u.shape[1], u.shape[-1]
        flat_u = u.reshape(B * N, P, Q)
        flat_a = a.reshape(B * M, k, P)
        cols = _flat_index(idx, N).reshape(B * M, k)
        out = a.new_empty(B * M, k, Q)
        for j in range(k):
            out[:, j] = torch.bmm(flat_a[:, j].unsqueeze(1), flat_u.index_select(0, cols[:, j])).squeeze(1)
        ctx.save_for_backward(a, u, cols)
        return out.reshape(B, M, k, Q)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):
        a, u, cols = ctx.saved_tensors
        B, M, k, P = a.shape
        N, Q = u.shape[1], u.shape[-1]
        flat_u = u.reshape(B * N, P, Q)
        flat_a = a.reshape(B * M, k, P)
        grad = grad.reshape(B * M, k, Q)
        grad_a = torch.empty_like(flat_a) if ctx.needs_input_grad[0] else None
        grad_u = torch.zeros_like(flat_u) if ctx.needs_input_grad[1] else None
        for j in range(k):
            g = grad[:, j]
            if grad_a is not None:
                grad_a[:, j] = torch.bmm(flat_u.index_select(0, cols[:, j]), g.unsqueeze(-1)).squeeze(-1)
            if grad_u is not None:
                grad_u.index_add_(0, cols[:, j], flat_a[:, j].unsqueeze(-1) * g.unsqueeze(1))
        return (None if grad_a is None else grad_a.reshape(a.shape),
                None if grad_u is None else grad_u.reshape(u.shape), None)


def neighbour_bilinear(a: torch.Tensor, u: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``out[b, i, j] = a[b, i, j] @ u[b, idx[b, i, j]]``: ``a (B, M, k, P)``, ``u (B, N, P, Q)``,
    ``idx (B, M, k)`` -> ``(B, M, k, Q)``.

    Equal to ``(a.unsqueeze(-2) @ gather(u, idx)).squeeze(-2)`` (u's last two dimensions
    flattened for the gather), without keeping the gathered (B, M, k, P, Q) tensor: the
    neighbour slots are processed one at a time, and the backward pass gathers again
    (about 2x faster on CPU, and only ``a`` and ``u`` are saved for the backward).
    """
    if a.dim() != 4 or u.dim() != 4 or idx.dim() != 3 or tuple(a.shape[:3]) != tuple(idx.shape) \
            or u.shape[0] != a.shape[0] or u.shape[2] != a.shape[3]:
        raise ValueError(f"neighbour_bilinear: need a (B, M, k, P), u (B, N, P, Q) and idx (B, M, k), got "
                         f"{tuple(a.shape)}, {tuple(u.shape)} and {tuple(idx.shape)}")
    return _NeighbourBilinear.apply(a, u, idx)


def _fps_numpy(x: np.ndarray, m: int, start: int) -> np.ndarray:
    """FPS on one cloud, x (3, N) float32 contiguous; a tight numpy loop (fast on CPU)."""
    n = x.shape[1]
    idx = np.empty(m, dtype=np.int64)
    dist = np.full(n, np.inf, dtype=x.dtype)
    tmp = np.empty(n, dtype=x.dtype)
    d = np.empty(n, dtype=x.dtype)
    far = start
    for i in range(m):
        idx[i] = far
        np.subtract(x[0], x[0, far], out=tmp)
        np.multiply(tmp, tmp, out=d)
        for c in (1, 2):
            np.subtract(x[c], x[c, far], out=tmp)
            tmp *= tmp
            d += tmp
        np.minimum(dist, d, out=dist)
        far = int(dist.argmax())
    return idx


def farthest_point_sample(xyz: torch.Tensor, m: int, start: str | int = "farthest",
                          generator: torch.Generator | None = None) -> torch.Tensor:
    """Farthest point sampling: ``m`` indices per cloud, ``(B, m)`` long.

    Args:
        xyz: ``(B, N, 3)``.
        m: samples per cloud, ``1 <= m <= N``.
        start: ``"farthest"`` (default; the point farthest from the centroid, which
            does not depend on the point order), ``"first"`` (index 0, as in the
            PointNet++ CUDA kernel), ``"random"`` (uniform, from ``generator``) or an
            int index.
    Each next sample is the point farthest from those already chosen (ties go to the
    lowest index).  On CPU the loop runs in numpy, which is several times faster than
    a loop of small torch operations; on other devices it runs in torch.
    """
    _check_points("xyz", xyz)
    B, N, _ = xyz.shape
    if not 1 <= m <= N:
        raise ValueError(f"farthest_point_sample: m must be in [1, {N}], got {m}")
    if start == "farthest":
        c = xyz.mean(1, keepdim=True)
        first = ((xyz - c) ** 2).sum(-1).argmax(-1)
    elif start == "first":
        first = torch.zeros(B, dtype=torch.long, device=xyz.device)
    elif start == "random":
        first = torch.randint(N, (B,), generator=generator,
                              device="cpu").to(xyz.device)
    elif isinstance(start, (int, np.integer)) and 0 <= int(start) < N:
        first = torch.full((B,), int(start), dtype=torch.long, device=xyz.device)
    else:
        raise ValueError(f"farthest_point_sample: bad start {start!r}")

    xyz = xyz.detach()
    if xyz.device.type == "cpu":
        x = xyz.float().transpose(1, 2).contiguous().numpy()  # (B, 3, N)
        out = np.stack([_fps_numpy(x[b], m, int(first[b])) for b in range(B)])
        return torch.from_numpy(out)
    return _fps_torch(xyz, m, first)


def _fps_torch(xyz: torch.Tensor, m: int, first: torch.Tensor) -> torch.Tensor:
    """FPS as a loop of batched torch operations (any device)."""
    B, N, _ = xyz.shape
    idx = torch.empty(B, m, dtype=torch.long, device=xyz.device)
    dist = torch.full((B, N), float("inf"), dtype=xyz.dtype, device=xyz.device)
    ar = torch.arange(B, device=xyz.device)
    far = first.to(xyz.device)
    for i in range(m):
        idx[:, i] = far
        d = ((xyz - xyz[ar, far].unsqueeze(1)) ** 2).sum(-1)
        torch.minimum(dist, d, out=dist)
        far = dist.argmax(-1)
    return idx


def ball_query(xyz: torch.Tensor, new_xyz: torch.Tensor, radius: float, nsample: int,
               dist2: torch.Tensor | None = None) -> torch.Tensor:
    """PointNet++ ball query: ``(B, M, nsample)`` indices into ``xyz``.

    For each centre of ``new_xyz (B, M, 3)``, the first ``nsample`` points of
    ``xyz (B, N, 3)`` (in index order) with squared distance ``< radius**2``; when
    fewer are found the slots are filled with the first one found, and an empty ball
    (possible only if the centre is not one of the points) gets its nearest point.
    ``dist2 (B, M, N)`` may be passed when already computed (several radii).
    """
    _check_points("xyz", xyz)
    _check_points("new_xyz", new_xyz)
    if nsample < 1 or not radius > 0:
        raise ValueError(f"ball_query: need nsample >= 1 and radius > 0, got {nsample}, {radius}")
    B, N, _ = xyz.shape
    M = new_xyz.shape[1]
    if dist2 is None:
        dist2 = square_distance(new_xyz, xyz)
    # Index of every point inside the ball, N for those outside; the nsample
    # smallest are the first nsample inside points in index order.
    itype = torch.int32 if N < 2**31 - 1 else torch.long  # halves the (B, M, N) key
    arange = torch.arange(N, device=xyz.device, dtype=itype)
    key = torch.where(dist2 < radius * radius, arange, torch.tensor(N, dtype=itype, device=xyz.device))
    first = key.topk(min(nsample, N), dim=-1, largest=False, sorted=True)[0].long()
    empty = first[..., 0] == N
    if bool(empty.any()):
        first[..., 0] = torch.where(empty, dist2.argmin(-1), first[..., 0])
    if nsample > N:
        first = torch.cat([first, first.new_full((B, M, nsample - N), N)], -1)
    return torch.where(first == N, first[..., :1], first)


def three_nn_interpolate(unknown: torch.Tensor, known: torch.Tensor,
                         known_feats: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Interpolate ``known_feats (B, m, C)`` at ``unknown (B, n, 3)`` -> ``(B, n, C)``.

    Inverse-distance weights ``1 / (d + eps)`` over the 3 nearest known points
    (all of them when ``m < 3``), normalised to sum to 1 (d = Euclidean distance, as
    in the PointNet++ kernel).
    """
    _check_points("unknown", unknown)
    _check_points("known", known)
    if known_feats.dim() != 3 or known_feats.shape[:2] != known.shape[:2]:
        raise ValueError(f"three_nn_interpolate: known_feats {tuple(known_feats.shape)} "
                         f"does not match known {tuple(known.shape)}")
    k = min(3, known.shape[1])
    d2, idx = knn(unknown, known, k)
    w = 1.0 / (d2.sqrt() + eps)
    w = w / w.sum(-1, keepdim=True)
    return (gather(known_feats, idx) * w.unsqueeze(-1)).sum(2)


_P = 2147483647  # 2**31 - 1


def canonical_order(xyz: torch.Tensor) -> torch.Tensor:
    """A permutation ``(B, N)`` that depends only on the point coordinates.

    Points are sorted by a hash of the bit patterns of their float32 coordinates, so
    any reordering of the input yields the same sorted cloud (exactly; only
    duplicates, which are interchangeable, and hash collisions, probability about
    N**2 / 2**32, keep their input order).  The hash is pseudo-random in space, so
    "the first points in canonical order" is an unbiased subset, like the arbitrary
    index order PointNet++ was designed for.  Integer arithmetic: the same on every
    device.
    """
    _check_points("xyz", xyz)
    bits = xyz.detach().float().contiguous().view(torch.int32).long() & 0xFFFFFFFF
    h = (bits[..., 0] * 73856093) ^ (bits[..., 1] * 19349663) ^ (bits[..., 2] * 83492791)
    h = h % _P
    for _ in range(2):  # two MINSTD rounds to mix the low bits
        h = (h * 48271) % _P
    return torch.argsort(h, dim=-1, stable=True)
