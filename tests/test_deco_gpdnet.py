"""DeCo's local convolution: GPDNet's (as published) and the mean_edgeconv ablation.

The GPDNet convolution is checked against a slow per-edge loop written from the
published formula; ``mean_edgeconv`` against the encoder as it was before the option
existed (the code of commit 42fc02b, read with git); old checkpoints, whose configs
lack ``local_conv``, against their behaviour.
"""
from __future__ import annotations

import dataclasses
import importlib.util
import subprocess
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
import yaml

from l2g.models import ops
from l2g.models.encoders import (DECO_LOCAL_CONVS, DeCoEncoder, _GPDConv, _GraphConv, build_encoder,
                                 legacy_encoder_kwargs)

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
BASE_COMMIT = "42fc02b"  # the last commit before local_conv existed


def cloud(n, b=1, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, n, 3, generator=g) * torch.tensor([0.6, 0.6, 0.8]) - torch.tensor([0.3, 0.3, 0.0])


def randomise_(module, seed=0, scale=0.5):
    """Every parameter random (biases too), so that each term of the formula counts."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g, dtype=p.dtype) * scale)
    return module


# ------------------------------------------------------------ the formula, edge by edge


def published_roll(v, shift):
    """GPDNet's ``myroll``: the last ``shift`` entries move to the front."""
    d = v.shape[-1] - shift % v.shape[-1]
    return torch.cat([v[d:], v[:d]])


def published_factor(a, weight, bias, stride, rank, width):
    """``reshape(R x width)`` of [a W, roll(a, 2 stride) W, roll(a, 3 stride) W, ...] + bias."""
    blocks = [a] + [published_roll(a, (s + 1) * stride) for s in range(1, -(-width // stride))]
    flat = torch.cat([blk @ weight for blk in blocks])[: rank * width]
    return flat.view(rank, width) + bias


def slow_gpd_conv(conv, h, idx):
    """One cloud h (N, C), neighbours idx (N, k): explicit loops over points and edges."""
    n, k = idx.shape
    out = torch.empty(n, conv.cout, dtype=h.dtype)
    for i in range(n):
        acc = conv.self_weight @ h[i]                                          # self loop
        for j in idx[i].tolist():
            label = h[j] - h[i]
            a = F.leaky_relu(conv.fnet_weight @ label + conv.fnet_bias, 0.02)
            t1 = published_factor(a, conv.theta1_weight, conv.theta1_bias, conv.stride, conv.rank, conv.cin)
            t2 = published_factor(a, conv.theta2_weight, conv.theta2_bias, conv.stride, conv.rank, conv.cout)
            lam = conv.thetal_weight @ a + conv.thetal_bias
            edge_operator = t2.t() @ torch.diag(lam) @ t1                      # (C', C), rank <= R
            acc = acc + torch.exp(-(label @ label) / 10) * (edge_operator @ h[j])
        out[i] = acc / (k + 1) + conv.bias
    return out


@pytest.mark.parametrize("cin, cout, rank, stride", [
    (6, 6, 2, 2),   # three blocks, shifts 0, 4, 6 = 0: the published pattern (99, 33 -> 0, 66, 0)
    (5, 5, 3, 2),   # blocks overrun R x C and are cut
    (6, 4, 2, 2),   # C' != C
])
def test_gpd_conv_equals_the_per_edge_formula(cin, cout, rank, stride):
    torch.manual_seed(0)
    conv = randomise_(_GPDConv(cin, cout, rank, stride).double())
    g = torch.Generator().manual_seed(1)
    h = torch.randn(2, 7, cin, generator=g, dtype=torch.float64)
    idx = torch.stack([torch.stack([torch.randperm(6, generator=g)[:3] for _ in range(7)]) for _ in range(2)])
    idx = idx + (idx >= torch.arange(7).view(1, 7, 1)).long()              # neighbours, self excluded
    got = conv(h, idx)
    assert got.shape == (2, 7, cout)
    for b in range(2):
        torch.testing.assert_close(got[b], slow_gpd_conv(conv, h[b], idx[b]), rtol=1e-10, atol=1e-12)


def test_gpd_conv_hand_checked_case():
    """FNet weights zero: every edge operator is B2^T diag(lambda) B1 with a = LeakyReLU(b0)."""
    conv = _GPDConv(2, 2, rank=1, stride=1).double()
    with torch.no_grad():
        for p in conv.parameters():
            p.zero_()
        conv.fnet_bias.copy_(torch.tensor([1.0, -1.0]))       # a = (1, -0.02)
        conv.thetal_weight.copy_(torch.tensor([[2.0, 0.0]]))  # lambda = 2
        conv.theta1_bias.copy_(torch.tensor([[1.0, 0.0]]))    # T1 = [1, 0]
        conv.theta2_bias.copy_(torch.tensor([[0.0, 3.0]]))    # T2 = [0, 3]
        conv.self_weight.copy_(torch.eye(2))
        conv.bias.copy_(torch.tensor([0.5, 0.0]))
    h = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]], dtype=torch.float64)
    idx = torch.tensor([[[1, 2], [0, 2], [0, 1]]])
    # point 0: self (0, 0); edge to 1: |d|^2 = 1, T1 h_1 = 1, message (0, 3 * 2 * 1);
    # edge to 2: T1 h_2 = 0.  (self + messages) / 3 + bias
    want0 = torch.tensor([0.0, 6.0 * torch.exp(torch.tensor(-0.1)).item()]) / 3 + torch.tensor([0.5, 0.0])
    got = conv(h, idx)
    torch.testing.assert_close(got[0, 0], want0.double())
    # point 2: self (0, 2); edges to 0 (T1 h_0 = 0) and 1 (|d|^2 = 5, T1 h_1 = 1)
    want2 = (torch.tensor([0.0, 2.0]) + torch.tensor([0.0, 6.0]) * torch.exp(torch.tensor(-0.5))) / 3 \
        + torch.tensor([0.5, 0.0])
    torch.testing.assert_close(got[0, 2], want2.double())


def test_neighbour_bilinear_matches_the_gathered_product_with_its_gradient():
    g = torch.Generator().manual_seed(2)
    a = torch.randn(2, 9, 4, 5, dtype=torch.float64, generator=g, requires_grad=True)
    u = torch.randn(2, 11, 5, 3, dtype=torch.float64, generator=g, requires_grad=True)
    idx = torch.randint(11, (2, 9, 4), generator=g)
    idx[:, 0, 1] = idx[:, 0, 0]                             # a repeated neighbour
    ref = (a.unsqueeze(-2) @ ops.gather(u.flatten(2), idx).unflatten(-1, (5, 3))).squeeze(-2)
    torch.testing.assert_close(ops.neighbour_bilinear(a, u, idx), ref)
    assert torch.autograd.gradcheck(lambda x, y: ops.neighbour_bilinear(x, y, idx), (a, u))
    with pytest.raises(ValueError, match="neighbour_bilinear"):
        ops.neighbour_bilinear(a, u[:, :, :4], idx)


def test_no_per_edge_matrix_is_kept():
    """The largest tensor saved for the backward pass is per-edge (F + 1) or per-point (F + 1) R,
    never per-edge (F + 1) R (a rank factor), let alone F x F."""
    B, N, k, C, R = 2, 64, 8, 20, 11
    conv = _GPDConv(C, C, R)
    h = torch.randn(B, N, C, requires_grad=True)
    idx = ops.knn(h.detach(), h.detach(), k + 1, exact=False)[1][..., 1:]
    sizes = []
    with torch.autograd.graph.saved_tensors_hooks(lambda t: sizes.append(t.numel()) or t, lambda t: t):
        out = conv(h, idx)
    out.sum().backward()
    assert max(sizes) <= max(B * N * k * (C + 1), B * N * (C + 1) * R) < B * N * k * (C + 1) * R


def test_published_sizes():
    enc = build_encoder("deco")
    assert enc.config["local_conv"] == "gpdnet" and enc.config["k_local"] == 8
    convs = [conv for block in enc.local_blocks for conv in block]
    assert len(convs) == 6 and all(isinstance(c, _GPDConv) for c in convs)
    c = convs[0]
    assert (c.cin, c.cout, c.fnet, c.rank, c.stride) == (99, 99, 99, 11, 33)
    assert c.shifts(99) == [0, 66, 0]
    assert c.theta1_weight.shape == (99, 33 * 11) and c.theta1_bias.shape == (11, 99)
    assert c.theta2_weight.shape == (99, 33 * 11) and c.theta2_bias.shape == (11, 99)
    assert c.thetal_weight.shape == (11, 99) and c.self_weight.shape == (99, 99)
    assert sum(p.numel() for p in c.parameters()) == 94952
    mean = build_encoder("deco", local_conv="mean_edgeconv")
    assert sum(p.numel() for p in mean.local_blocks[0][0].parameters()) == 19701
    with pytest.raises(ValueError, match="local_conv must be one of"):
        build_encoder("deco", local_conv="edgeconv")


# ------------------------------------------------------------------- the encoder with it


@pytest.mark.parametrize("dynamic", [True, False])
@pytest.mark.parametrize("b, n", [(1, 2), (2, 5), (2, 9), (1, 300)])
def test_shapes_with_both_graphs_and_tiny_clouds(dynamic, b, n):
    torch.manual_seed(0)
    enc = build_encoder("deco", width=0.25, dynamic_graph=dynamic).eval()
    with torch.no_grad():
        p, g = enc(cloud(n, b=b, seed=n))
    assert p.shape == (b, n, 128) and g.shape == (b, 1152)
    assert torch.isfinite(p).all() and torch.isfinite(g).all()


@pytest.mark.parametrize("dynamic", [True, False])
def test_gradients_reach_every_parameter_of_every_gpd_conv(dynamic):
    torch.manual_seed(0)
    enc = build_encoder("deco", width=0.25, dynamic_graph=dynamic).train()
    p, g = enc(cloud(96, b=2, seed=3))
    (p.square().mean() + g.square().mean()).backward()
    names = [n for n, _ in enc.named_parameters() if n.startswith("local_blocks.")]
    assert len(names) == 6 * 10
    for name, param in enc.named_parameters():
        if name.startswith("local_blocks."):
            assert param.grad is not None and param.grad.abs().sum() > 0, name


@pytest.mark.parametrize("dynamic", [True, False])
def test_point_features_are_permutation_equivariant(dynamic):
    torch.manual_seed(0)
    enc = randomise_(build_encoder("deco", width=0.25, dynamic_graph=dynamic), seed=4, scale=0.3).eval()
    x = cloud(200, b=2, seed=5)
    perm = torch.randperm(200, generator=torch.Generator().manual_seed(6))
    with torch.no_grad():
        p, g = enc(x)
        pp, gp = enc(x[:, perm])
        local, local_p = enc.local_branch(x), enc.local_branch(x[:, perm])
    assert local.abs().max() > 0
    torch.testing.assert_close(local[:, perm], local_p, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(p[:, perm], pp, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(g, gp, rtol=1e-4, atol=1e-5)


# ------------------------------------------------ mean_edgeconv: the encoder as it was


def _encoders_at(commit):
    try:
        src = subprocess.run(["git", "show", f"{commit}:src/l2g/models/encoders.py"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip(f"git or commit {commit} not available")
    import l2g.models  # noqa: F401  (the package its relative imports resolve in)
    name = f"l2g.models._encoders_at_{commit}"
    module = importlib.util.module_from_spec(importlib.util.spec_from_loader(name, loader=None))
    module.__package__ = "l2g.models"
    exec(compile(src, f"encoders.py@{commit}", "exec"), module.__dict__)
    return module


@pytest.mark.parametrize("dynamic", [True, False])
def test_mean_edgeconv_is_the_encoder_before_the_option_bit_for_bit(dynamic):
    old_module = _encoders_at(BASE_COMMIT)
    torch.manual_seed(7)
    old = old_module.DeCoEncoder(width=0.25, dynamic_graph=dynamic).train()
    torch.manual_seed(7)
    new = DeCoEncoder(width=0.25, dynamic_graph=dynamic, local_conv="mean_edgeconv").train()
    assert isinstance(new.local_blocks[0][0], _GraphConv)
    a, b = old.state_dict(), new.state_dict()
    assert list(a) == list(b)                              # the same names: checkpoints load
    assert all(torch.equal(a[key], b[key]) for key in a)   # the same seeded initialisation
    x = cloud(150, b=2, seed=8)
    (po, go), (pn, gn) = old(x), new(x)
    assert torch.equal(po, pn) and torch.equal(go, gn)
    (po.square().mean() + go.mean()).backward()
    (pn.square().mean() + gn.mean()).backward()
    for (name, p), q in zip(old.named_parameters(), new.parameters()):
        if name.startswith(("denoise_head.", "projector.")):
            assert p.grad is None and q.grad is None       # pretraining heads, unused here
        else:
            assert torch.equal(p.grad, q.grad), name
    # and with a state dict of the old encoder loaded (what an old checkpoint holds)
    torch.manual_seed(9)
    other = DeCoEncoder(width=0.25, dynamic_graph=dynamic, local_conv="mean_edgeconv")
    other.load_state_dict(old.state_dict())
    with torch.no_grad():
        assert torch.equal(other(x)[0], old(x)[0])


# -------------------------------------------------------------- checkpoints, old and new


def test_old_encoder_checkpoint_without_the_key_loads_as_mean_edgeconv(tmp_path):
    from l2g.models import deco_pretrain as dp
    torch.manual_seed(0)
    enc = build_encoder("deco", width=0.25, dynamic_graph=False, local_conv="mean_edgeconv").eval()
    path = dp.save_encoder(enc, tmp_path / "enc.pt")
    payload = torch.load(path, weights_only=True)
    assert payload["config"]["local_conv"] == "mean_edgeconv"      # new files record it
    del payload["config"]["local_conv"]                            # as written before the option
    torch.save(payload, tmp_path / "old.pt")
    back = dp.load_encoder(tmp_path / "old.pt")
    assert back.config["local_conv"] == "mean_edgeconv"
    x = cloud(80, seed=1)
    with torch.no_grad():
        assert torch.equal(back(x)[0], enc(x)[0])
    gpd = dp.load_encoder(dp.save_encoder(build_encoder("deco", width=0.25), tmp_path / "gpd.pt"))
    assert gpd.config["local_conv"] == "gpdnet"


def _without_local_conv(path, out):
    """The checkpoint at ``path`` as it was written before ``local_conv`` existed (its
    encoder settings without it), saved to ``out``; returns ``out``."""
    payload = torch.load(path, weights_only=True)
    del payload["config"]["encoder_kwargs"]["local_conv"]
    torch.save(payload, out)
    return out


def test_old_l2g_checkpoints_load_as_mean_edgeconv(tmp_path):
    from l2g.models.l2g import L2G, load_checkpoint, save_checkpoint
    small = dict(n_samples=8, neighbourhood=8)
    torch.manual_seed(0)
    old = L2G(encoder="deco", encoder_kwargs=dict(width=0.25, dynamic_graph=False,
                                                   local_conv="mean_edgeconv"), **small)
    path = save_checkpoint(old, tmp_path / "l2g.pt")
    loaded, _ = load_checkpoint(_without_local_conv(path, tmp_path / "old.pt"))
    assert loaded.encoder.config["local_conv"] == "mean_edgeconv"
    assert loaded.config["encoder_kwargs"]["local_conv"] == "mean_edgeconv"
    for a, b in zip(old.state_dict().values(), loaded.state_dict().values()):
        assert torch.equal(a, b)
    # a model built with the encoder's defaults once recorded no encoder settings at all
    torch.manual_seed(0)
    default = L2G(encoder="deco", encoder_kwargs=dict(local_conv="mean_edgeconv"), **small)
    payload = torch.load(save_checkpoint(default, tmp_path / "d.pt"), weights_only=True)
    payload["config"]["encoder_kwargs"] = None
    torch.save(payload, tmp_path / "old_default.pt")
    loaded, _ = load_checkpoint(tmp_path / "old_default.pt")
    assert loaded.encoder.config == DeCoEncoder(local_conv="mean_edgeconv").config


def test_new_checkpoints_record_the_local_conv_and_reload_it(tmp_path):
    from l2g.models.gpnet import GPNet
    from l2g.models.gpnet import load_checkpoint as load_gpnet
    from l2g.models.gpnet import save_checkpoint as save_gpnet
    from l2g.models.l2g import L2G, load_checkpoint, save_checkpoint
    model = L2G(encoder="deco", encoder_kwargs={"width": 0.25}, n_samples=8, neighbourhood=8)
    assert model.config["encoder_kwargs"]["local_conv"] == "gpdnet"   # defaults recorded
    loaded, _ = load_checkpoint(save_checkpoint(model, tmp_path / "l2g.pt"))
    assert isinstance(loaded.encoder.local_blocks[0][0], _GPDConv) and loaded.config == model.config
    gp = GPNet(encoder="deco", encoder_kwargs={"width": 0.25, "local_conv": "mean_edgeconv"})
    path = save_gpnet(gp, tmp_path / "gpnet.pt")
    back, _ = load_gpnet(_without_local_conv(path, tmp_path / "old_gpnet.pt"))
    assert back.encoder.config["local_conv"] == "mean_edgeconv"
    assert load_gpnet(path)[0].encoder.config["local_conv"] == "mean_edgeconv"


def test_legacy_defaults_touch_only_deco():
    assert legacy_encoder_kwargs("deco", None) == {"local_conv": "mean_edgeconv"}
    assert legacy_encoder_kwargs("deco", {"local_conv": "gpdnet"}) == {"local_conv": "gpdnet"}
    assert legacy_encoder_kwargs("pointnet2", None) is None
    assert legacy_encoder_kwargs("pointnet", {"width": 0.5}) == {"width": 0.5}


# --------------------------------------------------------------------------- params


def test_params_key_is_validated_and_reaches_the_encoder(tmp_path):
    from l2g.config import DECO_LOCAL_CONVS as CONFIG_CONVS
    from l2g.config import ConfigError, load_params
    from l2g.train import build_model
    assert CONFIG_CONVS is DECO_LOCAL_CONVS     # one definition, the parameters'
    params = load_params(ROOT / "params.yaml")
    assert params.pretrain.deco_local_conv == "mean_edgeconv"    # the committed results' setting
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    raw["pretrain"]["deco_local_conv"] = "gpdnet_typo"
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="pretrain.deco_local_conv must be one of gpdnet, mean_edgeconv"):
        load_params(tmp_path / "params.yaml")
    scratch = {"method": "l2g", "encoder": "deco", "pretrained": False, "classifier_variant": False}
    for conv in DECO_LOCAL_CONVS:
        p = dataclasses.replace(params, pretrain=dataclasses.replace(params.pretrain, deco_local_conv=conv),
                                l2g=dataclasses.replace(params.l2g, n_samples=8, neighbourhood=8))
        model = build_model(scratch, p)
        assert model.encoder.config["local_conv"] == conv
        assert model.config["encoder_kwargs"]["local_conv"] == conv
