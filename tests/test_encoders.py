"""Point-cloud operators and encoders: semantics, invariances, shapes, gradients, errors."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from l2g.models import ops
from l2g.models.encoders import (DeCoEncoder, PointNet2Encoder, PointNetEncoder, _EdgeConv,
                                 _GraphConv, build_encoder)

torch.set_num_threads(1)

# Small widths: these tests are about logic, not capacity.
SMALL = {
    "pointnet": dict(width=0.25),
    "pointnet2": dict(width=0.25),
    "deco": dict(width=0.25),                                  # local_conv="gpdnet"
    "deco_static": dict(width=0.25, dynamic_graph=False),
    "deco_mean": dict(width=0.25, local_conv="mean_edgeconv"),
    "deco_static_mean": dict(width=0.25, dynamic_graph=False, local_conv="mean_edgeconv"),
}


def make(key, seed=0):
    torch.manual_seed(seed)
    name = "deco" if key.startswith("deco") else key
    return build_encoder(name, **SMALL[key]).eval()


def cloud(n, b=1, seed=0):
    g = torch.Generator().manual_seed(seed)
    # an object-like cloud in the normalised table frame
    return torch.rand(b, n, 3, generator=g) * torch.tensor([0.6, 0.6, 0.8]) - torch.tensor([0.3, 0.3, 0.0])


# ------------------------------------------------------------------------------- ops


@pytest.mark.parametrize("method", ["brute", "kdtree"])
def test_knn_matches_cdist(method):
    x = cloud(700, b=2, seed=1).double()
    q = x[:, :50]
    ref_d, ref_i = (torch.cdist(q, x) ** 2).topk(10, largest=False)
    d, i = ops.knn(q, x, 10, method=method)
    assert torch.equal(i, ref_i)
    assert torch.allclose(d, ref_d, atol=1e-12)
    assert (d[..., 1:] >= d[..., :-1]).all()
    assert torch.equal(d[:, :, 0], torch.zeros_like(d[:, :, 0]))  # query points are in x


def test_knn_chunked_and_high_dim():
    x = torch.randn(2, 300, 16, generator=torch.Generator().manual_seed(0))
    _, i1 = ops.knn(x, x, 8)
    _, i2 = ops.knn(x, x, 8, chunk_size=7)
    assert torch.equal(i1, i2)
    with pytest.raises(ValueError, match="k must be"):
        ops.knn(x, x, 301)


def test_knn_20000_points():
    x = cloud(20000, seed=2)
    d, i = ops.knn(x[:, :100], x, 16)
    assert i.shape == (1, 100, 16) and torch.equal(i[0, :, 0], torch.arange(100))


def test_fps_properties():
    x = cloud(500, b=2, seed=3)
    idx = ops.farthest_point_sample(x, 64)
    assert idx.shape == (2, 64)
    for b in range(2):
        assert len(set(idx[b].tolist())) == 64
        far = ((x[b] - x[b].mean(0)) ** 2).sum(-1).argmax()
        assert idx[b, 0] == far
    # the numpy (CPU) loop and the torch loop (other devices) agree
    assert torch.equal(idx, ops._fps_torch(x, 64, idx[:, 0]))
    # the sample is a function of the set, not of the order
    perm = torch.randperm(500, generator=torch.Generator().manual_seed(0))
    idx_p = ops.farthest_point_sample(x[:, perm], 64)
    assert torch.equal(perm[idx_p], idx)
    with pytest.raises(ValueError):
        ops.farthest_point_sample(x, 501)


def test_ball_query_semantics():
    x = cloud(400, b=2, seed=4)
    centres = x[:, :30]
    idx = ops.ball_query(x, centres, 0.15, 16)
    for b in range(2):
        for m in range(30):
            inside = (((x[b] - centres[b, m]) ** 2).sum(-1) < 0.15 ** 2).nonzero().flatten()[:16].tolist()
            assert idx[b, m].tolist() == inside + [inside[0]] * (16 - len(inside))
    # more samples than points, and an empty ball (centre away from the cloud)
    small = cloud(5, seed=5)
    assert ops.ball_query(small, small, 10.0, 8).shape == (1, 5, 8)
    far = torch.full((1, 1, 3), 9.0)
    assert ops.ball_query(small, far, 0.1, 3)[0, 0].tolist() == [ops.knn(far, small, 1)[1].item()] * 3


def test_gather_and_neighbour_max():
    g = torch.Generator().manual_seed(6)
    x = torch.randn(2, 50, 4, dtype=torch.float64, generator=g, requires_grad=True)
    idx = torch.randint(50, (2, 20, 5), generator=g)
    got = ops.gather(x, idx)
    assert torch.equal(got[1, 3, 2], x[1, idx[1, 3, 2]])
    assert torch.equal(ops.neighbour_max(x, idx), got.amax(2))
    assert torch.autograd.gradcheck(ops.neighbour_max, (x, idx))


def test_three_nn_interpolate():
    known = cloud(60, b=2, seed=7)
    f = torch.randn(2, 60, 5, generator=torch.Generator().manual_seed(7))
    assert torch.allclose(ops.three_nn_interpolate(known[:, :10], known, f), f[:, :10], atol=1e-5)
    q = cloud(30, b=2, seed=8)
    out = ops.three_nn_interpolate(q, known, torch.ones(2, 60, 5))
    assert torch.allclose(out, torch.ones_like(out))  # weights sum to 1
    assert ops.three_nn_interpolate(q, known[:, :2], f[:, :2]).shape == (2, 30, 5)


def test_canonical_order_is_order_free():
    x = cloud(300, seed=9)
    perm = torch.randperm(300, generator=torch.Generator().manual_seed(1))
    a = ops.gather(x, ops.canonical_order(x))
    b = ops.gather(x[:, perm], ops.canonical_order(x[:, perm]))
    assert torch.equal(a, b)


# ------------------------------------------------------------ exact rewrites of layers


def test_edgeconv_equals_textbook_form():
    torch.manual_seed(0)
    ec = _EdgeConv(5, 7)
    x = torch.randn(2, 40, 5)
    idx = ops.knn(x, x, 6)[1]
    xi = x.unsqueeze(2).expand(-1, -1, 6, -1)
    edge = torch.cat([xi, ops.gather(x, idx) - xi], -1)
    ref = F.leaky_relu(ec.lin(edge), 0.2).amax(2)
    assert torch.allclose(ec(x, idx), ref, atol=1e-5)


def test_graphconv_equals_mean_of_edge_messages():
    torch.manual_seed(0)
    gc = _GraphConv(5, 7)
    h = torch.randn(1, 30, 5)
    idx = ops.knn(h, h, 5)[1][..., 1:]
    hi = h.unsqueeze(2).expand(-1, -1, 4, -1)
    ref = gc.lin(torch.cat([hi, ops.gather(h, idx) - hi], -1)).mean(2)
    assert torch.allclose(gc(h, ops.mean_operator(idx, 30)), ref, atol=1e-5)


def test_neighbour_mean_is_the_gathered_mean_with_its_gradient():
    g = torch.Generator().manual_seed(8)
    x = torch.randn(2, 30, 4, dtype=torch.float64, generator=g, requires_grad=True)
    idx = torch.randint(30, (2, 12, 5), generator=g)      # 12 rows of 5 over 30 points
    idx[:, 0, 1] = idx[:, 0, 0]                           # a repeated neighbour counts twice
    op = ops.mean_operator(idx, 30, torch.float64)
    assert op.matrix.shape == (24, 60) and op.transpose.shape == (60, 24)
    torch.testing.assert_close(op.transpose.to_dense(), op.matrix.to_dense().t())
    torch.testing.assert_close(ops.neighbour_mean(x, op), ops.gather(x, idx).mean(2))
    assert torch.autograd.gradcheck(lambda t: ops.neighbour_mean(t, op), (x,))
    with torch.no_grad():                                 # no transpose without gradients
        assert ops.mean_operator(idx, 30).transpose is None
    with pytest.raises(ValueError, match=r"operator is for \(B, N\) = \(2, 30\)"):
        ops.neighbour_mean(x.reshape(1, 60, 4), op)       # same B*N, other batches
    with pytest.raises(ValueError, match="indices must lie in"):
        ops.mean_operator(idx, 20)


def test_neighbour_max_sparse_route_equals_the_loop():
    g = torch.Generator().manual_seed(9)
    x = torch.randn(2, 40, 6, generator=g, requires_grad=True)
    idx = torch.randint(40, (2, 25, 7), generator=g)
    w = torch.randn(2, 25, 6, generator=g)
    sparse = ops.neighbour_max(x, idx)                    # CPU: the max-reducing sparse product
    (gs,) = torch.autograd.grad((sparse * w).sum(), x)
    loop = ops._NeighbourMax.apply(x, idx)                # the route of other devices
    (gl,) = torch.autograd.grad((loop * w).sum(), x)
    assert torch.equal(sparse, loop)
    torch.testing.assert_close(gs, gl)


def test_deco_global_pools_before_its_activation():
    torch.manual_seed(1)
    enc = DeCoEncoder(width=0.25, dynamic_graph=False)
    xyz = torch.rand(1, 64, 3)
    idx = enc.xyz_graph(xyz)
    x, outs = xyz, []
    for ec in enc.edge_convs:
        x = ec(x, idx)
        outs.append(x)
    textbook = F.leaky_relu(enc.global_fuse(torch.cat(outs, -1)), 0.2).amax(1)
    torch.testing.assert_close(enc.global_branch(xyz, idx), textbook)


# --------------------------------------------------------------------------- encoders


def test_build_encoder():
    assert isinstance(build_encoder("pointnet", width=0.25), PointNetEncoder)
    assert isinstance(build_encoder("pointnet2", width=0.25), PointNet2Encoder)
    assert isinstance(build_encoder("deco", width=0.25), DeCoEncoder)
    with pytest.raises(ValueError, match="unknown encoder"):
        build_encoder("dgcnn")


@pytest.mark.parametrize("key", list(SMALL))
@pytest.mark.parametrize("n", [20, 300])
def test_output_shapes(key, n):
    enc = make(key)
    with torch.no_grad():
        p, g = enc(cloud(n, b=2))
    assert p.shape == (2, n, 128) and g.shape == (2, 1152)
    assert torch.isfinite(p).all() and torch.isfinite(g).all()


def test_tiny_and_huge_clouds():
    with torch.no_grad():
        assert make("pointnet2")(cloud(1))[0].shape == (1, 1, 128)
        assert make("deco")(cloud(2))[0].shape == (1, 2, 128)
        p, g = make("pointnet")(cloud(20000))
    assert p.shape == (1, 20000, 128) and g.shape == (1, 1152)


@pytest.mark.parametrize("key", list(SMALL))
def test_permutation_invariance_and_equivariance(key):
    enc = make(key)
    x = cloud(256, b=2, seed=11)
    perm = torch.randperm(256, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        p, g = enc(x)
        pp, gp = enc(x[:, perm])
    assert torch.allclose(g, gp, atol=1e-5)
    assert torch.allclose(p[:, perm], pp, atol=1e-5)


@pytest.mark.parametrize("key", list(SMALL))
def test_translation_changes_features_deterministically(key):
    # Documented behaviour: no centring, absolute position is seen by the encoder.
    enc = make(key)
    x = cloud(200, seed=12)
    with torch.no_grad():
        p1, g1 = enc(x)
        p2, g2 = enc(x.clone())
        _, gt = enc(x + torch.tensor([0.2, -0.1, 0.05]))
    assert torch.equal(g1, g2) and torch.equal(p1, p2)
    assert (g1 - gt).abs().max() > 1e-3


def test_batch_elements_are_independent():
    enc = make("deco")
    x = cloud(100, b=3, seed=13)
    with torch.no_grad():
        _, g = enc(x)
        _, g1 = enc(x[1:2])
    assert torch.allclose(g[1:2], g1, atol=1e-5)


@pytest.mark.parametrize("key", list(SMALL))
def test_gradients_reach_every_parameter(key):
    enc = make(key).train()
    p, g = enc(cloud(128, b=2, seed=14))
    (p.square().mean() + g.square().mean()).backward()
    heads = ("denoise_head.", "projector.")
    for name, param in enc.named_parameters():
        if name.startswith(heads):
            continue  # pretraining heads: covered in test_deco_pretrain.py
        assert param.grad is not None and param.grad.abs().sum() > 0, name


@pytest.mark.parametrize("key", ["pointnet", "pointnet2", "deco"])
def test_bad_input_raises_value_error(key):
    enc = make(key)
    bad_inf = torch.zeros(1, 4, 3)
    bad_inf[0, 2, 1] = float("inf")
    cases = [
        (r"shape \(B, N, 3\)", torch.zeros(10, 3)),
        (r"shape \(B, N, 3\)", torch.zeros(1, 10, 2)),
        ("empty", torch.zeros(1, 0, 3)),
        ("NaN or inf", torch.tensor([[[0.0, float("nan"), 0.0]] * 4])),
        ("NaN or inf", bad_inf),
        ("floating point", torch.zeros(1, 4, 3, dtype=torch.long)),
        ("torch.Tensor", np.zeros((1, 4, 3))),
    ]
    for what, x in cases:
        with pytest.raises(ValueError, match=what):
            enc(x)


def test_deco_needs_two_points():
    with pytest.raises(ValueError, match="at least 2 points"):
        make("deco")(torch.zeros(1, 1, 3))


def test_paper_sizes_and_width():
    full = build_encoder("deco")
    assert full.local_pre.layers[-1].out_features == 99
    assert [ec.lin.out_features for ec in full.edge_convs] == [64, 64, 128, 256]
    assert full.global_fuse.in_features == 512 and full.global_fuse.out_features == 1024
    assert full.projector[0].in_features == 1024 and full.projector[-1].out_features == 128
    p2 = build_encoder("pointnet2")
    assert [sa.npoint for sa in p2.sa] == [1024, 256, 64, 16]
    assert [sa.out_ch for sa in p2.sa] == [96, 256, 512, 1024]
    small = build_encoder("deco", width=0.25)
    assert sum(p.numel() for p in small.parameters()) < sum(p.numel() for p in full.parameters())


def test_double_precision_and_device_agnostic():
    enc = make("pointnet2").double()
    p, g = enc(cloud(64).double())
    assert p.dtype == torch.float64
    if torch.cuda.is_available():
        enc_c = make("deco").cuda()
        p, g = enc_c(cloud(64).cuda())
        assert p.is_cuda
