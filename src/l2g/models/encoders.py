"""Point-cloud encoders: PointNet, PointNet++ (MSG) and DeCo, in plain PyTorch.

Interface (docs/CONTRACTS.md)::

    enc = build_encoder("deco")                # "pointnet" | "pointnet2" | "deco"
    point_feats, global_feat = enc(xyz)        # xyz (B, N, 3), normalised frame
    # point_feats (B, N, 128), global_feat (B, 1152)

Common rules
------------
* No BatchNorm and no other normalisation layer: the thesis trains with one shape per
  step.  Weights use He (Kaiming) normal initialisation and zero biases, which keeps
  activations at a usable scale without normalisation.
* Any number of points N >= ``min_points`` (1 for PointNet and PointNet++, 2 for
  DeCo).  Where N is smaller than a sampling size (PointNet++'s npoint) or a
  neighbourhood size (k), the size is clamped to N: a level keeps all its points
  and a kNN graph takes all of them.
* **Translation: the encoders do not centre the cloud.**  The clouds come in the
  table frame divided by (0.11, 0.11, 0.22), and absolute position matters for
  grasping, so every encoder sees absolute coordinates (PointNet and DeCo through
  their first layers, PointNet++ through the absolute xyz given as input features,
  ``abs_xyz=True``).  Translating a cloud therefore changes its features.
* Permutation: the global feature is invariant and the point features are
  equivariant under a reordering of the points.  PointNet and DeCo are so by
  construction (max-pooling, kNN graphs).  PointNet++'s ball query takes "the first
  nsample points of the ball in index order", which depends on the order; the
  encoder therefore first sorts the cloud into :func:`~l2g.models.ops.canonical_order`
  (a hash of the coordinates) and starts farthest point sampling from the point
  farthest from the centroid, so its output is a function of the point set.
* ``width`` scales every hidden layer (1.0 = the paper sizes); the output sizes
  (128 per point, 1152 global, and the 1024-d global parts) never change.
* Input validation: a non-tensor, a shape other than (B, N, 3), an empty cloud,
  NaN / inf or too few points raise one ``ValueError`` naming the problem.
* Device-agnostic: the same code runs on CPU and CUDA.  On CPU three operators take
  a faster route with the same result: farthest point sampling loops in numpy, kNN
  on 3-d points uses scipy's KD-tree, and the neighbour max is a max-reducing sparse
  product (see :mod:`l2g.models.ops`).

Cost-saving rewrites (exactly the same functions as the textbook layers)
-----------------------------------------------------------------------
* A linear layer on a concatenation is split into per-point linear maps computed
  *before* gathering neighbours: ``W [x_j - c, f_j] = (W_x x_j + W_f f_j) - W_x c``
  (PointNet++ grouping), ``W [x_i, x_j - x_i] = (W_1 - W_2) x_i + W_2 x_j``
  (EdgeConv), and ``W interp(f) = interp(W f)`` (feature propagation, interpolation
  being linear).  The parameters are the usual ``nn.Linear`` on the concatenation.
* EdgeConv is ``max_j LeakyReLU(W [x_i, x_j - x_i])``; LeakyReLU is increasing, so
  this equals ``LeakyReLU((W_1 - W_2) x_i + b + max_j W_2 x_j)``, and the max over
  neighbours is :func:`~l2g.models.ops.neighbour_max`, which never builds the
  (B, N, k, C) edge tensor.
* The ``mean_edgeconv`` ablation of DeCo's local convolution, ``mean_j W [h_i, h_j - h_i]``,
  is ``(W_1 - W_2) h_i + W_2 mean_j h_j``, the mean a sparse product with the graph's
  :func:`~l2g.models.ops.mean_operator` (built once, used by all six layers).
* GPDNet's edge-conditioned convolution (DeCo's local branch, :class:`_GPDConv`) never
  builds a per-edge weight matrix, nor even a per-edge rank-R factor for its output
  side: ``Theta1_ij h_j = [a_ij, 1] . U(h_j)`` with ``U(h)`` a per-point linear map of
  ``h`` (computed once per point, then gathered), and ``sum_j Theta2_ij^T y_ij =
  V^T sum_j [a_ij, 1] (x) y_ij`` (the neighbour sum taken before the product with the
  fixed tensor V).  :func:`~l2g.models.ops.neighbour_bilinear` applies ``U(h_j)`` one
  neighbour slot at a time, so no (B, N, k, (F + 1) R) tensor is kept either: the
  largest tensors kept for the backward pass are (B, N, k, F + 1) and (B, N, (F + 1) R).
* DGCNN's global feature ``max_N LeakyReLU(W x + b)`` is ``LeakyReLU(max_N (W x) + b)``
  (both maps increasing per channel): the activation runs on (B, 1024), not (B, N, 1024).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from l2g.config import DECO_LOCAL_CONVS

from . import ops

__all__ = [
    "POINT_DIM",
    "GLOBAL_DIM",
    "PointEncoder",
    "PointNetEncoder",
    "PointNet2Encoder",
    "DeCoEncoder",
    "DECO_LOCAL_CONVS",
    "build_encoder",
    "ENCODERS",
    "LEGACY_DEFAULTS",
    "legacy_encoder_kwargs",
    "recorded_encoder_kwargs",
]

POINT_DIM = 128
GLOBAL_DIM = 1152

def _scaled(c: int, width: float) -> int:
    return max(1, int(round(c * width)))


def _he_init(module: nn.Module, negative_slope: float) -> None:
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.kaiming_normal_(m.weight, a=negative_slope, nonlinearity="leaky_relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def _act(x: torch.Tensor, negative_slope: float) -> torch.Tensor:
    """ReLU (slope 0) or LeakyReLU, in place (x is always a fresh intermediate)."""
    if negative_slope == 0.0:
        return F.relu(x, inplace=True)
    return F.leaky_relu(x, negative_slope, inplace=True)


class _MLP(nn.Module):
    """Shared MLP over the last dimension; activation after every layer."""

    def __init__(self, channels: list[int], negative_slope: float = 0.0):
        super().__init__()
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(channels[:-1], channels[1:]))
        self.negative_slope = negative_slope

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for lin in self.layers:
            x = _act(lin(x), self.negative_slope)
        return x


class PointEncoder(nn.Module):
    """Base class: input validation and the ``config`` used by checkpoints."""

    name = "base"
    min_points = 1
    point_dim = POINT_DIM
    global_dim = GLOBAL_DIM

    def __init__(self, **config):
        super().__init__()
        self.config = dict(config)

    def validate(self, xyz) -> torch.Tensor:
        """Check ``xyz`` (B, N, 3) and cast it to the parameters' dtype and device."""
        cls = type(self).__name__
        if not isinstance(xyz, torch.Tensor):
            raise ValueError(f"{cls}: xyz must be a torch.Tensor, got {type(xyz).__name__}")
        if xyz.dim() != 3 or xyz.shape[-1] != 3:
            raise ValueError(f"{cls}: xyz must have shape (B, N, 3), got {tuple(xyz.shape)}")
        B, N, _ = xyz.shape
        if B == 0 or N == 0:
            raise ValueError(f"{cls}: empty input (B={B}, N={N})")
        if N < self.min_points:
            raise ValueError(f"{cls}: needs at least {self.min_points} points per cloud, got {N}")
        if not xyz.is_floating_point():
            raise ValueError(f"{cls}: xyz must be floating point, got {xyz.dtype}")
        if not bool(torch.isfinite(xyz).all()):
            raise ValueError(f"{cls}: xyz contains NaN or inf")
        p = next(self.parameters())
        return xyz.to(device=p.device, dtype=p.dtype)

    def forward(self, xyz: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.encode(self.validate(xyz))

    def encode(self, xyz: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def extra_repr(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.config.items())


# ----------------------------------------------------------------------------- PointNet


class PointNetEncoder(PointEncoder):
    """PointNet (segmentation form, no T-Nets).

    ``local = MLP(3 -> 64 -> 64)``, ``g = max_N MLP(64 -> 64 -> 128 -> 1024)``,
    point features ``MLP([local, g] -> 256 -> 128)``; global = [max_N point (128), g].
    """

    name = "pointnet"

    def __init__(self, width: float = 1.0):
        super().__init__(width=width)
        w = lambda c: _scaled(c, width)  # noqa: E731
        self.local = _MLP([3, w(64), w(64)])
        self.deep = _MLP([w(64), w(64), w(128), 1024])
        self.head_in = nn.Linear(w(64) + 1024, w(256))  # applied to [local, g] (split)
        self.head_out = nn.Linear(w(256), POINT_DIM)
        _he_init(self, 0.0)

    def encode(self, xyz):
        local = self.local(xyz)
        g = self.deep(local).amax(1)  # (B, 1024)
        c = local.shape[-1]
        w = self.head_in.weight
        h = F.linear(local, w[:, :c]) + F.linear(g, w[:, c:], self.head_in.bias).unsqueeze(1)
        point = _act(self.head_out(_act(h, 0.0)), 0.0)
        return point, torch.cat([point.amax(1), g], -1)


# --------------------------------------------------------------------------- PointNet++


class _SetAbstractionMSG(nn.Module):
    """Multi-scale grouping set abstraction (Qi et al. 2017), no normalisation."""

    def __init__(self, npoint, radii, nsamples, in_ch, mlps):
        super().__init__()
        self.npoint, self.radii, self.nsamples = npoint, list(radii), list(nsamples)
        self.in_ch = in_ch
        self.branches = nn.ModuleList()
        for mlp in mlps:
            first = nn.Linear(3 + in_ch, mlp[0])  # on [x_j - centre, f_j]
            self.branches.append(nn.ModuleList([first, _MLP(list(mlp))]))
        self.out_ch = sum(m[-1] for m in mlps)

    def forward(self, xyz, feats):
        N = xyz.shape[1]
        m = min(self.npoint, N)
        if m < N:
            new_xyz = ops.gather(xyz, ops.farthest_point_sample(xyz, m))
        else:
            new_xyz = xyz
        d2 = ops.square_distance(new_xyz, xyz)
        outs = []
        for r, ns, (first, mlp) in zip(self.radii, self.nsamples, self.branches):
            idx = ops.ball_query(xyz, new_xyz, r, ns, dist2=d2)  # (B, m, ns)
            w_xyz = first.weight[:, :3]
            pre = F.linear(xyz, w_xyz)
            if feats is not None:
                pre = pre + F.linear(feats, first.weight[:, 3:])
            centre = F.linear(new_xyz, w_xyz) - first.bias
            h = _act(ops.gather(pre, idx) - centre.unsqueeze(2), 0.0)
            outs.append(mlp(h).amax(2))
        return new_xyz, torch.cat(outs, -1)


class _FeaturePropagation(nn.Module):
    """Interpolate coarse features to finer points, concatenate skip features, MLP."""

    def __init__(self, known_ch, skip_ch, mlp):
        super().__init__()
        self.known_ch = known_ch
        self.first = nn.Linear(known_ch + skip_ch, mlp[0])  # on [interp(f_known), f_skip]
        self.mlp = _MLP(list(mlp))

    def forward(self, xyz, known_xyz, skip, known_feats):
        w = self.first.weight
        h = ops.three_nn_interpolate(xyz, known_xyz, F.linear(known_feats, w[:, :self.known_ch]))
        h = h + self.first.bias
        if skip is not None:
            h = h + F.linear(skip, w[:, self.known_ch:])
        return self.mlp(_act(h, 0.0))


class PointNet2Encoder(PointEncoder):
    """PointNet++ MSG as used by GPNet (Pointnet2.PyTorch ``pointnet2_msg`` sizes).

    Set abstraction npoint 1024 / 256 / 64 / 16, radii [.05, .1] / [.1, .2] /
    [.2, .4] / [.4, .8], nsample 16 / 32, MLPs [[16,16,32],[32,32,64]],
    [[64,64,128],[64,96,128]], [[128,196,256],[128,196,256]],
    [[256,256,512],[256,384,512]] (level outputs 96 / 256 / 512 / 1024); feature
    propagation [512,512], [512,512], [256,256], [128,128] back to every point.
    Global = [max_N point (128), max over the 16 last-level centroids (1024)].
    ``abs_xyz=True`` feeds the absolute coordinates as the input point features
    (the grouping itself only sees relative coordinates).
    """

    name = "pointnet2"

    def __init__(self, width: float = 1.0, npoints=(1024, 256, 64, 16),
                 radii=((0.05, 0.1), (0.1, 0.2), (0.2, 0.4), (0.4, 0.8)),
                 nsamples=((16, 32), (16, 32), (16, 32), (16, 32)), abs_xyz: bool = True):
        npoints = [int(n) for n in npoints]
        radii = [[float(r) for r in rr] for rr in radii]
        nsamples = [[int(s) for s in ss] for ss in nsamples]
        if not (len(npoints) == len(radii) == len(nsamples) == 4):
            raise ValueError("PointNet2Encoder: npoints, radii and nsamples need 4 levels")
        super().__init__(width=width, npoints=npoints, radii=radii, nsamples=nsamples,
                         abs_xyz=abs_xyz)
        w = lambda c: _scaled(c, width)  # noqa: E731
        mlps = [[[16, 16, 32], [32, 32, 64]], [[64, 64, 128], [64, 96, 128]],
                [[128, 196, 256], [128, 196, 256]], [[256, 256, 512], [256, 384, 512]]]
        mlps = [[[w(c) for c in m] for m in level] for level in mlps]
        for m in mlps[-1]:
            m[-1] = 512  # last level = 1024 channels, part of the global feature
        in_ch = 3 if abs_xyz else 0
        chans = [in_ch]
        self.sa = nn.ModuleList()
        for npoint, rr, ss, level in zip(npoints, radii, nsamples, mlps):
            sa = _SetAbstractionMSG(npoint, rr, ss, chans[-1], level)
            self.sa.append(sa)
            chans.append(sa.out_ch)
        fp_mlps = [[w(128), POINT_DIM], [w(256), w(256)], [w(512), w(512)], [w(512), w(512)]]
        self.fp = nn.ModuleList()
        for i in range(3, -1, -1):  # coarsest first
            known = chans[4] if i == 3 else fp_mlps[i + 1][-1]
            self.fp.append(_FeaturePropagation(known, chans[i], fp_mlps[i]))
        _he_init(self, 0.0)

    def encode(self, xyz):
        order = ops.canonical_order(xyz)
        xyz = ops.gather(xyz, order)
        xyzs = [xyz]
        feats = [xyz if self.config["abs_xyz"] else None]
        for sa in self.sa:
            x, f = sa(xyzs[-1], feats[-1])
            xyzs.append(x)
            feats.append(f)
        h = feats[4]
        for j, fp in enumerate(self.fp):
            i = 3 - j
            h = fp(xyzs[i], xyzs[i + 1], feats[i], h)
        point = ops.gather(h, torch.argsort(order, dim=-1))  # back to the input order
        return point, torch.cat([point.amax(1), feats[4].amax(1)], -1)


# --------------------------------------------------------------------------------- DeCo


class _EdgeConv(nn.Module):
    """DGCNN EdgeConv: ``max_j LeakyReLU(W [x_i, x_j - x_i] + b)`` over a kNN graph."""

    def __init__(self, cin, cout, negative_slope=0.2):
        super().__init__()
        self.cin = cin
        self.lin = nn.Linear(2 * cin, cout)
        self.negative_slope = negative_slope

    def forward(self, x, idx):  # x (B, N, C), idx (B, N, k)
        w1, w2 = self.lin.weight[:, :self.cin], self.lin.weight[:, self.cin:]
        centre = F.linear(x, w1 - w2, self.lin.bias)
        best = ops.neighbour_max(F.linear(x, w2), idx)
        return _act(centre + best, self.negative_slope)


class _GraphConv(nn.Module):
    """The ``mean_edgeconv`` convolution of the local branch (an ablation of DeCo).

    ``h_i' = mean_j W [h_i, h_j - h_i] + b = (W_1 - W_2) h_i + W_2 mean_j h_j + b``
    over the kNN graph (self excluded): a mean-aggregated EdgeConv, lighter than
    GPDNet's edge-conditioned convolution (:class:`_GPDConv`, DeCo as published) and
    the local convolution of every model trained before that one was built.  The
    neighbour mean is a sparse product with the graph's :func:`~l2g.models.ops.mean_operator`.
    """

    def __init__(self, cin, cout):
        super().__init__()
        self.cin = cin
        self.lin = nn.Linear(2 * cin, cout)

    def forward(self, h, mean_op):
        w1, w2 = self.lin.weight[:, :self.cin], self.lin.weight[:, self.cin:]
        return F.linear(h, w1 - w2, self.lin.bias) + F.linear(ops.neighbour_mean(h, mean_op), w2)


class _GPDConv(nn.Module):
    """GPDNet's graph convolution (Pistilli et al. 2020) as DeCo's local branch uses it.

    For point i, its k nearest neighbours j (self excluded) and input features h (C)::

        a_ij   = LeakyReLU_0.02(W0 (h_j - h_i) + b0)                    (F = C, the "FNet")
        T1_ij  = reshape_{R x C}(a_ij W1_hat) + B1                        (R x C)
        T2_ij  = reshape_{R x C'}(a_ij W2_hat) + B2                       (R x C')
        l_ij   = Wl a_ij + bl                                             (R)
        m_ij   = T2_ij^T diag(l_ij) T1_ij h_j                             (C')
        h_i'   = (W_sl h_i + sum_j exp(-|h_j - h_i|^2 / 10) m_ij) / (k + 1) + b

    The edge operator ``T2^T diag(l) T1`` is a rank-R (R = 11) matrix conditioned on the
    feature difference; the neighbour's own features h_j are what it transforms.
    ``W_hat`` is partially circulant: a (F, stride R) matrix W applied to circularly
    shifted copies of a_ij, block s using the shift 0 (s = 0) or (s + 1) stride (mod F),
    the ceil(C / stride) blocks concatenated and cut to R C entries.  In the published
    sizes (C = F = 99, stride 33) the shifts are 0, 66 and 99 = 0, so the third block
    repeats the first.  The edge weights exp(-d / 10) use the squared feature distance
    without normalisation; the self loop (no bias of its own) and the k messages are
    averaged by the division by k + 1 and one bias b is added.  No activation inside:
    the caller applies LeakyReLU 0.2.  Initialisation as published: W0 and W_sl Xavier
    normal, W1 and W2 N(0, 1 / (sqrt(F) sqrt(C))), Wl N(0, 1 / sqrt(R)), biases zero.
    Without BatchNorm (L2G builds DeCo with ``bn=False``) a convolution so initialised
    shrinks its input about 10x (the messages start near zero, the self loop is divided
    by k + 1), so at initialisation a residual block passes h nearly unchanged.

    Two details of the published PyTorch code (L2G's and DeCo's ``GPDNet.py``) differ
    from GPDNet's TensorFlow original: the FNet's LeakyReLU slope is 0.02 there (TF's
    default, 0.2, in the original) -- 0.02 is used here; and the summed messages, laid
    out (B N, C'), are reshaped to (B, C', N) instead of (B, N, C'), which mixes points
    and channels -- here they stay (B, N, C') as in the original (and in the paper's
    formula), which keeps the layer permutation equivariant.

    Computed without per-edge operators: ``T1_ij h_j = [a_ij, 1] . U(h_j)`` with U a
    per-point linear map of h (computed per point, gathered per edge), and the sum over
    j of ``T2_ij^T y_ij`` is ``V^T sum_j [a_ij, 1] (x) y_ij``, the neighbour sum taken
    before the product with V; ``W0 (h_j - h_i) = W0 h_j - W0 h_i`` per point too.
    """

    fnet_slope = 0.02  # LeakyReLU slope inside the FNet (the L2G / DeCo PyTorch code)
    distance_scale = 10.0

    def __init__(self, cin: int, cout: int, rank: int = 11, stride: int | None = None):
        super().__init__()
        stride = -(-cin // 3) if stride is None else int(stride)
        if rank < 1 or not 1 <= stride <= min(cin, cout):
            raise ValueError(f"_GPDConv: need rank >= 1 and 1 <= stride <= {min(cin, cout)}, "
                             f"got rank={rank}, stride={stride}")
        self.cin, self.cout, self.rank, self.stride = int(cin), int(cout), int(rank), stride
        f = self.fnet = self.cin
        self.fnet_weight = nn.Parameter(torch.empty(f, cin))            # W0 (F, C)
        self.fnet_bias = nn.Parameter(torch.empty(f))
        self.theta1_weight = nn.Parameter(torch.empty(f, stride * rank))  # W1 (F, stride R)
        self.theta1_bias = nn.Parameter(torch.empty(rank, cin))           # B1 (R, C)
        self.theta2_weight = nn.Parameter(torch.empty(f, stride * rank))  # W2 (F, stride R)
        self.theta2_bias = nn.Parameter(torch.empty(rank, cout))          # B2 (R, C')
        self.thetal_weight = nn.Parameter(torch.empty(rank, f))           # Wl (R, F)
        self.thetal_bias = nn.Parameter(torch.empty(rank))
        self.self_weight = nn.Parameter(torch.empty(cout, cin))           # W_sl (C', C)
        self.bias = nn.Parameter(torch.empty(cout))                       # b (C')
        self.reset_parameters()

    @torch.no_grad()
    def reset_parameters(self) -> None:
        f, c, r = self.fnet, self.cin, self.rank
        nn.init.xavier_normal_(self.fnet_weight)
        nn.init.normal_(self.theta1_weight, 0.0, 1.0 / math.sqrt(f * c))
        nn.init.normal_(self.theta2_weight, 0.0, 1.0 / math.sqrt(f * c))
        nn.init.normal_(self.thetal_weight, 0.0, 1.0 / math.sqrt(r))
        nn.init.xavier_normal_(self.self_weight)
        for b in (self.fnet_bias, self.theta1_bias, self.theta2_bias, self.thetal_bias, self.bias):
            nn.init.zeros_(b)

    def shifts(self, width: int) -> list[int]:
        """The circular shifts of a_ij, one per block of the factor of output size R x width."""
        n = -(-width // self.stride)
        return [0] + [((s + 1) * self.stride) % self.fnet for s in range(1, n)]

    def factor_weight(self, weight: torch.Tensor, width: int) -> torch.Tensor:
        """``W_hat`` (F, R width): ``reshape(a W_hat)`` is the factor's (R, width) matrix.

        ``roll(a, s) @ W == a @ roll(W, -s, rows)``: the shifts move to the weight.
        """
        blocks = [weight if s == 0 else weight.roll(-s, 0) for s in self.shifts(width)]
        return torch.cat(blocks, 1)[:, :self.rank * width]

    def _factor(self, weight, bias, width):
        """(F + 1, R, width): the factor's weight and, as the last row, its bias."""
        w = self.factor_weight(weight, width).reshape(self.fnet, self.rank, width)
        return torch.cat([w, bias.unsqueeze(0)], 0)

    def forward(self, h: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:  # h (B, N, C), idx (B, N, k)
        B, N, _ = h.shape
        k, f, r = idx.shape[-1], self.fnet, self.rank
        diff = ops.gather(h, idx) - h.unsqueeze(2)                          # (B, N, k, C)
        weight = torch.exp(diff.square().sum(-1, keepdim=True) / -self.distance_scale)
        w0h = F.linear(h, self.fnet_weight)
        a = F.leaky_relu(ops.gather(w0h, idx) - (w0h - self.fnet_bias).unsqueeze(2),
                         self.fnet_slope)                                   # (B, N, k, F)
        lam = F.linear(a, self.thetal_weight, self.thetal_bias)             # (B, N, k, R)
        a1 = torch.cat([a, a.new_ones(a.shape[:-1] + (1,))], -1)            # (B, N, k, F + 1)
        u = self._factor(self.theta1_weight, self.theta1_bias, self.cin)    # (F + 1, R, C)
        uh = F.linear(h, u.reshape((f + 1) * r, self.cin)).view(B, N, f + 1, r)  # U(h), per point
        x = ops.neighbour_bilinear(a1, uh, idx)                             # T1_ij h_j (B, N, k, R)
        y = x * lam * weight
        zt = torch.matmul(y.transpose(-1, -2), a1)                          # (B, N, R, F + 1): sum_j
        v = self._factor(self.theta2_weight, self.theta2_bias, self.cout)   # (F + 1, R, C')
        messages = F.linear(zt.reshape(B, N, r * (f + 1)), v.transpose(0, 1).reshape(r * (f + 1), self.cout).t())
        return (F.linear(h, self.self_weight) + messages) / (k + 1) + self.bias


#: DeCo's local convolutions: GPDNet's (as published) and the mean-aggregated EdgeConv
#: (defined with the parameters, ``l2g.config.DECO_LOCAL_CONVS``).


class DeCoEncoder(PointEncoder):
    """DeCo encoder (Alberti et al.): a local denoising branch and a global DGCNN branch.

    Local branch (GPDNet's denoiser as DeCo and L2G use it, without BatchNorm as L2G
    trains it): MLP 3 -> 33 -> 66 -> 99, two residual blocks (``h + block(h)``) of
    three graph convolutions (each followed by LeakyReLU 0.2) at 99-d on a kNN-8
    graph (self excluded) shared by the block's three convolutions, Linear 99 -> 128.
    Global branch: DGCNN, k = 24 (self included), EdgeConv 64 / 64 / 128 / 256,
    concat 512 -> 1024, max-pool (the 1024-d global), Linear 1024 -> 128 broadcast to
    the points.  Point features = LeakyReLU_0.2(local + global broadcast) (128);
    global feature = [max_N point features (128), DGCNN global (1024)] = 1152.

    ``local_conv`` picks the local branch's graph convolution:

    * ``"gpdnet"`` (the default, DeCo as published): GPDNet's edge-conditioned
      convolution, :class:`_GPDConv` -- rank-11 edge operators computed from the
      feature differences by a partially circulant FNet, edge weights
      exp(-|h_j - h_i|^2 / 10), summed with a self loop and divided by k + 1.
      ~95 k parameters per convolution at width 1.
    * ``"mean_edgeconv"``: ``mean_j W [h_i, h_j - h_i] + b`` (:class:`_GraphConv`),
      ~20 k parameters per convolution, several times cheaper; the local convolution
      of every model trained before ``local_conv`` existed (checkpoints whose config
      lacks the key load with it, see :data:`LEGACY_DEFAULTS`).  Which one the
      pipeline trains is ``pretrain.deco_local_conv`` in params.yaml.

    ``dynamic_graph=True`` (DGCNN / GPDNet as published) rebuilds each kNN graph in
    feature space: EdgeConv 2-4 on their input features, each local residual block on
    its input features.  ``dynamic_graph=False`` (the fast CPU profile) builds one
    kNN-24 graph on xyz and uses it everywhere (its first 8 non-self neighbours for
    the local branch); the kNN searches dominate the CPU time.  Where N <= k the
    graphs take all the other points (k = N - 1 locally, N globally).

    Pretraining heads (unused by ``forward``): ``denoise_head`` (128 -> 64 -> 3,
    predicts the displacement from a noisy point to the clean one, on the local
    branch) and ``projector`` (1024 -> 512 -> 128, SimCLR projector on the DGCNN
    global).  See :meth:`denoise` and :meth:`project`.
    """

    name = "deco"
    min_points = 2
    gpd_rank = 11  # rank of GPDNet's edge operators (DeCo / L2G: rank_theta 11)

    def __init__(self, width: float = 1.0, k_local: int = 8, k_global: int = 24,
                 dynamic_graph: bool = True, local_conv: str = "gpdnet"):
        if k_local < 1 or k_global < 1:
            raise ValueError(f"DeCoEncoder: k_local and k_global must be >= 1, got {k_local}, {k_global}")
        if local_conv not in DECO_LOCAL_CONVS:
            raise ValueError(f"DeCoEncoder: local_conv must be one of {DECO_LOCAL_CONVS}, got {local_conv!r}")
        super().__init__(width=width, k_local=int(k_local), k_global=int(k_global),
                         dynamic_graph=bool(dynamic_graph), local_conv=str(local_conv))
        w = lambda c: _scaled(c, width)  # noqa: E731
        s = 0.2
        # local branch
        c = w(99)
        self.local_pre = _MLP([3, w(33), w(66), c], s)
        if local_conv == "gpdnet":
            # published: stride 33 = 99 / 3, i.e. three circulant blocks at any width
            self.local_blocks = nn.ModuleList(
                nn.ModuleList(_GPDConv(c, c, self.gpd_rank, -(-c // 3)) for _ in range(3))
                for _ in range(2))
        else:
            self.local_blocks = nn.ModuleList(
                nn.ModuleList(_GraphConv(c, c) for _ in range(3)) for _ in range(2))
        self.local_out = nn.Linear(c, POINT_DIM)
        # global branch (DGCNN)
        ec = [w(64), w(64), w(128), w(256)]
        self.edge_convs = nn.ModuleList(
            _EdgeConv(a, b, s) for a, b in zip([3] + ec[:-1], ec))
        self.global_fuse = nn.Linear(sum(ec), 1024)
        self.global_to_point = nn.Linear(1024, POINT_DIM)
        # pretraining heads
        self.denoise_head = nn.Sequential(nn.Linear(POINT_DIM, 64), nn.LeakyReLU(s), nn.Linear(64, 3))
        self.projector = nn.Sequential(nn.Linear(1024, 512), nn.ReLU(), nn.Linear(512, 128))
        _he_init(self, s)  # nn.Linear only: _GPDConv keeps its published initialisation

    # -- graphs
    def _knn(self, x, k, exclude_self=False):
        k = min(k + int(exclude_self), x.shape[1])
        idx = ops.knn(x, x, k, exact=False)[1]
        return idx[..., 1:] if exclude_self else idx

    def xyz_graph(self, xyz):
        """kNN-24 graph on xyz, self included (B, N, min(24, N))."""
        return self._knn(xyz, self.config["k_global"])

    def _local_graph_from_xyz(self, xyz, xyz_idx):
        k = min(self.config["k_local"], xyz.shape[1] - 1)
        if xyz_idx is not None and xyz_idx.shape[-1] >= k + 1:
            return xyz_idx[..., 1:k + 1]
        return self._knn(xyz, k, exclude_self=True)

    # -- branches
    def local_branch(self, xyz, xyz_idx=None):
        """Per-point local features (B, N, 128), before the sum with the global branch."""
        h = self.local_pre(xyz)
        k = self.config["k_local"]
        n = xyz.shape[1]
        # mean_edgeconv takes the graph as its sparse mean operator, gpdnet as indices
        mean = self.config["local_conv"] == "mean_edgeconv"
        static = None if self.config["dynamic_graph"] else self._local_graph_from_xyz(xyz, xyz_idx)
        if static is not None and mean:
            static = ops.mean_operator(static, n, h.dtype)
        for block in self.local_blocks:
            graph = static
            if graph is None:  # dynamic: a kNN graph on the block's input features
                graph = self._knn(h, k, exclude_self=True)
                if mean:
                    graph = ops.mean_operator(graph, n, h.dtype)
            r = h
            for conv in block:
                r = _act(conv(r, graph), 0.2)
            h = h + r
        return self.local_out(h)

    def global_branch(self, xyz, xyz_idx=None):
        """DGCNN global feature (B, 1024)."""
        idx = self.xyz_graph(xyz) if xyz_idx is None else xyz_idx
        x, outs = xyz, []
        for i, ec in enumerate(self.edge_convs):
            if i > 0 and self.config["dynamic_graph"]:
                idx = self._knn(x, self.config["k_global"])
            x = ec(x, idx)
            outs.append(x)
        # max_N act(W x + b) = act(max_N (W x) + b): act and + b are increasing, so they
        # run on the pooled (B, 1024) instead of the (B, N, 1024) tensor.
        fused = F.linear(torch.cat(outs, -1), self.global_fuse.weight).amax(1)
        return _act(fused + self.global_fuse.bias, 0.2)

    def encode(self, xyz):
        idx = self.xyz_graph(xyz)
        local = self.local_branch(xyz, idx)
        g = self.global_branch(xyz, idx)
        point = _act(local + self.global_to_point(g).unsqueeze(1), 0.2)
        return point, torch.cat([point.amax(1), g], -1)

    # -- pretext heads
    def denoise(self, noisy: torch.Tensor) -> torch.Tensor:
        """Denoised points (B, N, 3) = noisy + predicted displacement (local branch)."""
        noisy = self.validate(noisy)
        return noisy + self.denoise_head(self.local_branch(noisy))

    def project(self, xyz: torch.Tensor) -> torch.Tensor:
        """Contrastive embedding (B, 128) of the DGCNN global feature (not normalised)."""
        return self.projector(self.global_branch(self.validate(xyz)))


ENCODERS = {
    "pointnet": PointNetEncoder,
    "pointnet2": PointNet2Encoder,
    "deco": DeCoEncoder,
}


def build_encoder(name: str, **kw) -> PointEncoder:
    """Build an encoder by name ("pointnet", "pointnet2", "deco") with its keyword options."""
    if name not in ENCODERS:
        raise ValueError(f"unknown encoder {name!r}; choose one of {sorted(ENCODERS)}")
    return ENCODERS[name](**kw)


#: Encoder options added after checkpoints were first written, with the value that
#: rebuilds the encoders those checkpoints hold.  Models record their encoder's full
#: ``config`` (:func:`recorded_encoder_kwargs`), so a saved config without the key
#: predates the option.
LEGACY_DEFAULTS = {"deco": {"local_conv": "mean_edgeconv"}}


def legacy_encoder_kwargs(name: str, kwargs: dict | None) -> dict | None:
    """A saved encoder config (or None) with the options it predates set as they were then."""
    legacy = LEGACY_DEFAULTS.get(name)
    if not legacy:
        return kwargs
    out = dict(kwargs or {})
    for key, value in legacy.items():
        out.setdefault(key, value)
    return out


def recorded_encoder_kwargs(module: nn.Module, kwargs: dict | None = None) -> dict | None:
    """What a model's checkpoint records of its encoder: the module's full ``config``
    (every option, defaults included) when it has one, else ``kwargs``."""
    config = getattr(module, "config", None)
    if isinstance(config, dict):
        return dict(config)
    return dict(kwargs) if kwargs else None
