"""Tests of the L2G model (src/l2g/models/l2g.py): small clouds, small M, CPU, seconds."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from l2g import geometry
from l2g.models import l2g as l2g_mod
from l2g.models.l2g import (L2G, contacts_to_grasp_torch, load_checkpoint, match_targets,
                            quat_loss_torch, sampler_targets, save_checkpoint,
                            simplification_loss, soft_projection)

SMALL = dict(encoder="pointnet", n_samples=32, neighbourhood=16)


# --------------------------------------------------------------------------- fixtures
def make_cloud(n: int = 256, seed: int = 0) -> np.ndarray:
    """Points on the visible half of a 6 cm box resting on the table (world metres)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-0.03, 0.03, size=(n, 3))
    face = rng.integers(0, 3, size=n)
    p[np.arange(n), face] = 0.03                     # faces +x, +y, +z
    p[:, 2] += 0.03
    return p


def make_batch(n: int = 256, seed: int = 0, n_pos: int = 40, n_cls: int = 60) -> dict:
    rng = np.random.default_rng(seed)
    cloud = make_cloud(n, seed)
    # Positive grasps: pairs of cloud points closer than the gripper opening.
    i = rng.integers(0, n, size=4 * n_pos)
    j = rng.integers(0, n, size=4 * n_pos)
    w = np.linalg.norm(cloud[i] - cloud[j], axis=1)
    ok = (w > 0.01) & (w < 0.08)
    i, j = i[ok][:n_pos], j[ok][:n_pos]
    contacts = np.stack([cloud[i], cloud[j]], axis=1)
    cos = rng.uniform(-1, 1, size=len(i))
    centres, quats, _ = geometry.contacts_to_grasp(contacts[:, 0], contacts[:, 1], cos)
    # Classifier set: 30 % of them positives, the rest random pairs labelled negative.
    n_p = min(int(0.3 * n_cls), len(contacts))
    neg = np.stack([cloud[rng.integers(0, n, n_cls - n_p)],
                    cloud[rng.integers(0, n, n_cls - n_p)]], axis=1)
    cls_contacts = np.concatenate([contacts[:n_p], neg])
    cls_cos = np.concatenate([cos[:n_p], rng.uniform(-1, 1, n_cls - n_p)])
    cls_labels = np.concatenate([np.ones(n_p), np.zeros(n_cls - n_p)])
    t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
    return {"points": t(cloud), "pos_contacts": t(contacts), "pos_cos": t(cos),
            "pos_centers": t(centres), "pos_quats": t(quats), "cls_contacts": t(cls_contacts),
            "cls_cos": t(cls_cos), "cls_labels": t(cls_labels)}


@pytest.fixture(scope="module")
def batch():
    return make_batch()


def small_model(seed: int = 0, **kw) -> L2G:
    torch.manual_seed(seed)
    return L2G(**{**SMALL, **kw})


def confident_model(seed: int = 0, **kw) -> L2G:
    """A small model whose classifier says yes and whose c2 lands near the object."""
    model = small_model(seed, **kw)
    with torch.no_grad():
        model.cls_head[-1].bias.fill_(8.0)
        model.reg_c2[-1].weight.mul_(0.01)
        model.reg_c2[-1].bias.copy_(torch.tensor([0.0, 0.0, 0.3]))   # ~ (0, 0, 6.6 cm)
    return model


# --------------------------------------------------------------------------- geometry pieces
def test_normalizer_is_defined_once():
    from l2g.data import views
    from l2g.models import gpnet
    assert l2g_mod.NORMALIZER is views.NORMALIZER and gpnet.NORMALIZER is views.NORMALIZER
    np.testing.assert_array_equal(small_model().normalizer.numpy(), np.float32(views.NORMALIZER))


def test_soft_projection_limits():
    g = torch.Generator().manual_seed(0)
    points = torch.rand(1, 60, 3, generator=g)
    query = torch.rand(1, 7, 3, generator=g)
    d2 = ((query[0, :, None] - points[0, None]) ** 2).sum(-1)
    order = d2.argsort(dim=1)
    cold = soft_projection(query, points, k=10, sigma=1e-6)[0]
    torch.testing.assert_close(cold, points[0, order[:, 0]], atol=1e-5, rtol=0)
    hot = soft_projection(query, points, k=10, sigma=1e6)[0]
    torch.testing.assert_close(hot, points[0, order[:, :10]].mean(dim=1), atol=1e-5, rtol=0)
    # In between, the projection stays inside the neighbourhood and is differentiable.
    q = query.clone().requires_grad_(True)
    soft_projection(q, points, k=10, sigma=0.05).sum().backward()
    assert torch.isfinite(q.grad).all() and q.grad.abs().sum() > 0


def test_soft_projection_weights_hand_case():
    """A query at the origin, its two neighbours at squared distances 0.01 and 0.04: with
    sigma = 0.03 / ln 3 the weights are exp(-0.01 / sigma) : exp(-0.04 / sigma) = 3 : 1,
    so the projection is 3/4 (0.1, 0, 0) + 1/4 (0, 0.2, 0) = (0.075, 0.05, 0)."""
    points = torch.tensor([[[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]]])
    query = torch.zeros(1, 1, 3)
    out = soft_projection(query, points, k=2, sigma=0.03 / math.log(3.0))[0, 0]
    torch.testing.assert_close(out, torch.tensor([0.075, 0.05, 0.0]), atol=1e-6, rtol=0)


# t -> sigma = max(t^2, 0.01) (SampleNet); t = 0 and 1 alone cannot tell t^2 from t or |t|.
@pytest.mark.parametrize("t, sigma", [(1.0, 1.0), (0.0, 0.01), (0.5, 0.25), (-0.5, 0.25),
                                      (2.0, 4.0), (0.3, 0.09), (0.05, 0.01)])
def test_model_sigma_is_t_squared_with_a_floor(t, sigma):
    model = small_model()
    if t == 1.0:
        assert math.isclose(model.temperature.item(), 1.0)      # t starts at 1.0
    with torch.no_grad():
        model.temperature.fill_(t)
    assert math.isclose(model.sigma.item(), sigma, rel_tol=1e-6), (t, model.sigma.item())
    model.sigma.backward()
    # d sigma / dt = 2t above the floor, 0 on it
    grad = 2 * t if t * t > 0.01 else 0.0
    assert math.isclose(model.temperature.grad.item(), grad, rel_tol=1e-6, abs_tol=1e-9)


def test_contacts_to_grasp_torch_matches_numpy():
    rng = np.random.default_rng(1)
    c1 = rng.uniform(-0.05, 0.05, size=(200, 3))
    c2 = c1 + rng.normal(size=(200, 3)) * 0.03
    c2[0] = c1[0] + [0.0, 0.0, 0.04]                 # vertical closing axis
    c2[1] = c1[1] + [0.0, 0.0, -0.04]                # vertical, pointing down
    c2[2] = c1[2] + [0.03, 0.01, -0.02]              # downward axis: canonical flip
    cos = rng.uniform(-1, 1, size=200)
    cos[3], cos[4] = 1.0, -1.0
    ref_c, ref_q, ref_w = geometry.contacts_to_grasp(c1, c2, cos)
    t = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    cen, q, w = (x.numpy() for x in contacts_to_grasp_torch(t(c1), t(c2), t(cos)))
    np.testing.assert_allclose(cen, ref_c, atol=1e-12)
    np.testing.assert_allclose(w, ref_w, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(q * ref_q, axis=1)), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    # float32 and gradients
    c2t = t(c2).float().requires_grad_(True)
    _, q32, _ = contacts_to_grasp_torch(t(c1).float(), c2t, t(cos).float())
    np.testing.assert_allclose(np.abs(np.sum(q32.detach().numpy() * ref_q, axis=1)), 1.0, atol=1e-4)
    q32.sum().backward()
    assert torch.isfinite(c2t.grad).all()


def test_quat_loss_symmetry():
    rng = np.random.default_rng(2)
    q = torch.as_tensor(geometry.normalize(rng.normal(size=(20, 4))))
    half_turn = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=q.dtype).expand_as(q)
    flipped = l2g_mod.quat_multiply_torch(q, half_turn)
    assert quat_loss_torch(q, q).max() < 2e-3
    assert quat_loss_torch(q, -q).max() < 2e-3
    assert quat_loss_torch(q, flipped).max() < 2e-3
    # A quarter turn about z: the twin is a quarter turn too, half-angle pi / 4.
    quarter = torch.tensor([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)], dtype=q.dtype)
    other = l2g_mod.quat_multiply_torch(q, quarter.expand_as(q))
    torch.testing.assert_close(quat_loss_torch(q, other), torch.full((20,), math.pi / 4, dtype=q.dtype))
    # and it agrees with geometry.rotation_angle (twice the half-angle)
    r = torch.as_tensor(geometry.normalize(rng.normal(size=(20, 4))))
    ref = geometry.rotation_angle(q.numpy(), r.numpy())
    np.testing.assert_allclose(2 * quat_loss_torch(q, r).numpy(), ref, atol=1e-5)


def test_simplification_loss():
    a = torch.tensor([[0.0, 0, 0], [1.0, 0, 0]])
    b = torch.tensor([[0.0, 0, 0]])
    # gen->target: (0 + 1) / 2 mean, 1 max; target->gen: 0
    assert math.isclose(simplification_loss(a, b).item(), 1.5)
    assert math.isclose(simplification_loss(b, a).item(), 0.0 + 0.0 + 0.5)
    assert math.isclose(simplification_loss(b, a, gamma=2.0).item(), 1.0)


def test_neighbourhood_conv_is_the_conv2d_and_pads_small_clouds():
    torch.manual_seed(0)
    pool = l2g_mod.NeighbourhoodConv(5, 8)
    nbr = torch.randn(1, 7, 5, 8)                                       # (1, C, K, 128)
    ref = torch.relu(pool.conv(nbr.permute(0, 3, 1, 2)))[..., 0].permute(0, 2, 1)
    torch.testing.assert_close(pool(nbr), ref)
    # each output channel mixes every input channel of every rank (not one weight per rank)
    assert pool.conv.weight.shape == (8, 8, 1, 5)
    short = pool(nbr[:, :, :3])                                         # 3 < K neighbours
    padded = torch.cat([nbr[:, :, :3], nbr[:, :, 2:3].expand(-1, -1, 2, -1)], dim=2)
    torch.testing.assert_close(short, pool(padded))


def test_neighbourhood_conv_inference_kernel_follows_the_weights():
    torch.manual_seed(0)
    pool = l2g_mod.NeighbourhoodConv(5, 8)
    nbr = torch.randn(1, 7, 5, 8)
    conv = lambda: torch.relu(pool.conv(nbr.permute(0, 3, 1, 2)))[..., 0].permute(0, 2, 1)  # noqa: E731
    with torch.no_grad():
        torch.testing.assert_close(pool(nbr), conv())     # the kernel is cached here
        pool.conv.weight.mul_(-2.0)                       # as an optimiser step does, in place
        torch.testing.assert_close(pool(nbr), conv())
    pool.load_state_dict(l2g_mod.NeighbourhoodConv(5, 8).state_dict())
    with torch.no_grad():
        torch.testing.assert_close(pool(nbr), conv())
    pool(nbr).sum().backward()                            # with gradients: no cache, grads flow
    assert pool.conv.weight.grad.abs().sum() > 0


def test_neighbourhood_conv_adds_a_feature_to_every_neighbour_before_its_relu():
    torch.manual_seed(0)
    pool = l2g_mod.NeighbourhoodConv(5, 8)
    nbr, emb = torch.randn(1, 7, 5, 8), torch.randn(1, 7, 8)
    spread = nbr + emb[:, :, None, :]                                   # the original's sum
    ref = torch.relu(pool.conv(spread.permute(0, 3, 1, 2)))[..., 0].permute(0, 2, 1)
    torch.testing.assert_close(pool(nbr, added=emb), ref)
    # before the ReLU, not after it: the two differ wherever the ReLU clips
    assert (pool(nbr, added=emb) - (pool(nbr) + emb)).abs().max() > 1e-3
    short = pool(nbr[:, :, :3], added=emb)                              # padded clouds too
    padded = torch.cat([nbr[:, :, :3], nbr[:, :, 2:3].expand(-1, -1, 2, -1)], dim=2)
    torch.testing.assert_close(short, pool(padded, added=emb))


@pytest.mark.parametrize("fusion", ["before_pool", "after_pool"])
def test_classifier_fusion_follows_its_config(fusion):
    model = small_model(classifier_fusion=fusion)
    torch.manual_seed(1)
    nbr = torch.randn(1, 5, model.config["neighbourhood"], 128)
    c1, c2, cos = torch.rand(5, 3) - 0.5, torch.rand(5, 3) - 0.5, torch.rand(5) * 2 - 1
    emb = model.cls_grasp_mlp(torch.cat([c2, cos[:, None]], -1))
    h = model.cls_pool(nbr, added=emb[None])[0] if fusion == "before_pool" else model.cls_pool(nbr)[0] + emb
    with torch.no_grad():
        torch.testing.assert_close(model._classify(nbr, c1, c2, cos), model.cls_head(h)[:, 0])
    with pytest.raises(ValueError, match="classifier_fusion"):
        small_model(classifier_fusion="sideways")


def test_kaiming_init_of_the_heads_and_torch_default_of_the_sampler():
    torch.manual_seed(0)
    kaiming, default = small_model(init="kaiming"), small_model(init="torch")
    conv = kaiming.cls_pool.conv
    fan_in = conv.weight[0].numel()                                     # 128 channels x K ranks
    assert abs(conv.weight.std().item() / math.sqrt(2.0 / fan_in) - 1) < 0.05
    assert conv.bias.abs().max() == 0 and kaiming.cls_head[0].bias.abs().max() == 0
    # PyTorch's default is uniform with std 1 / sqrt(3 fan_in), sqrt(6) times narrower
    assert abs(default.cls_pool.conv.weight.std().item() / math.sqrt(1.0 / (3 * fan_in)) - 1) < 0.05
    assert default.cls_pool.conv.bias.abs().max() > 0
    # the sampler keeps PyTorch's default init under both (as the original's SampleNet)
    sampler = kaiming.sampler[0]
    assert sampler.bias.abs().max() > 0
    assert abs(sampler.weight.std().item() * math.sqrt(3 * sampler.in_features) - 1) < 0.05
    with pytest.raises(ValueError, match="init"):
        small_model(init="xavier")


def test_checkpoints_from_before_the_fusion_key_load_as_they_were_built(tmp_path):
    import l2g.models.checkpoint as ckpt_mod
    model = small_model(classifier_fusion="after_pool", init="torch")
    path = save_checkpoint(model, tmp_path / "old.pt")
    payload = ckpt_mod.read(path)
    for key in ("classifier_fusion", "init"):                           # as older files were
        del payload["config"][key]
    torch.save(payload, path)
    loaded, _ = load_checkpoint(path)
    assert loaded.config["classifier_fusion"] == "after_pool" and loaded.config["init"] == "torch"
    torch.manual_seed(1)
    nbr = torch.randn(1, 5, model.config["neighbourhood"], 128)
    c1, c2, cos = torch.rand(5, 3) - 0.5, torch.rand(5, 3) - 0.5, torch.rand(5) * 2 - 1
    with torch.no_grad():
        torch.testing.assert_close(loaded._classify(nbr, c1, c2, cos), model._classify(nbr, c1, c2, cos))


def test_heads_follow_the_original_layers():
    model = small_model()
    assert [m.out_features for m in model.reg_shared if isinstance(m, torch.nn.Linear)] == [128]
    assert [m.out_features for m in model.reg_c2 if isinstance(m, torch.nn.Linear)] == [256, 3]
    assert [m.out_features for m in model.reg_cos if isinstance(m, torch.nn.Linear)] == [256, 1]
    mlp = model.cls_grasp_mlp
    assert [m.out_features for m in mlp if isinstance(m, torch.nn.Linear)] == [64, 128]
    assert isinstance(mlp[-1], torch.nn.ReLU)                         # ReLU at its output


def test_sampler_targets_are_cloud_points_near_either_end():
    points = torch.tensor([[0.0, 0, 0], [0.003, 0, 0], [0.05, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    contacts = torch.tensor([[[0.001, 0, 0], [0.051, 0, 0]],           # both ends near points
                             [[0.001, 0, 0], [0.3, 0, 0]]])            # same c1, far c2
    got = sampler_targets(points, contacts)
    torch.testing.assert_close(got, points[[0, 1, 2]])                # unique, within 3.5 mm
    # no point within 3.5 mm: the nearest point of each first contact
    far = torch.tensor([[[0.09, 0, 0], [0.5, 0, 0]]])
    torch.testing.assert_close(sampler_targets(points, far), points[[3]])


def test_matching_takes_the_grasp_of_the_nearest_end_and_breaks_pitch_ties_at_random():
    contacts = torch.tensor([[[0.0, 0, 0], [0.05, 0, 0]],              # grasp 0
                             [[0.0, 0.1, 0], [0.05, 0.1, 0]],          # grasp 1
                             [[0.0, 0.1, 0], [0.05, 0.1, 0]]])         # grasp 2: pitch of 1
    c1 = torch.tensor([[0.049, 0.0, 0], [0.001, 0.1, 0], [0.06, 0.11, 0]])
    seen = set()
    for seed in range(40):
        pair = match_targets(c1, contacts, torch.Generator().manual_seed(seed)).tolist()
        assert pair[0] == 0 and pair[1] in (1, 2) and pair[2] in (1, 2)
        seen.add(pair[1])
    assert seen == {1, 2}                                              # ties: both pitches


def test_ends_a_rounding_error_apart_still_tie_but_a_millimetre_does_not():
    base = torch.tensor([[0.0, 0.1, 0], [0.05, 0.1, 0]])
    c1 = torch.tensor([[0.001, 0.1, 0]])
    for shift, both in ((3e-8, True), (1e-3, False)):
        contacts = torch.stack([base, base + torch.tensor([shift, 0.0, 0.0])])
        seen = {match_targets(c1, contacts, torch.Generator().manual_seed(s)).item() for s in range(30)}
        assert seen == ({0, 1} if both else {1})                       # 1 mm: grasp 1 is nearer


def _pinned_model():
    """A model whose contacts and regression are set by hand (4-point cloud, M = 2)."""
    torch.manual_seed(0)
    model = L2G(encoder="pointnet", n_samples=2, project_k=1, neighbourhood=4)
    norm = torch.tensor(l2g_mod.NORMALIZER, dtype=torch.float32)
    gen = torch.tensor([[0.0, 0.0, 0.02], [0.05, 0.08, 0.02]]) / norm    # -> cloud points 0, 3
    c2 = torch.tensor([0.04, 0.02, 0.03]) / norm
    with torch.no_grad():
        model.sampler[-1].weight.zero_()
        model.sampler[-1].bias.copy_(gen.reshape(-1))
        model.reg_c2[-1].weight.zero_()
        model.reg_c2[-1].bias.copy_(torch.atanh(c2))
        model.reg_cos[-1].weight.zero_()
        model.reg_cos[-1].bias.fill_(math.atanh(0.3))
    return model, c2 * norm


def test_centre_and_rotation_losses_on_a_hand_computed_case():
    cloud = np.array([[0.0, 0, 0.02], [0.05, 0, 0.02], [0.0, 0.08, 0.02], [0.05, 0.08, 0.02]])
    # grasp 0: (p2, p3) cos 0.5; grasps 1, 2: (p0, p1) at two pitches (a tie)
    contacts = np.array([[cloud[2], cloud[3]], [cloud[0], cloud[1]], [cloud[0], cloud[1]]])
    cos = np.array([0.5, 1.0, -0.2])
    centres, quats, _ = geometry.contacts_to_grasp(contacts[:, 0], contacts[:, 1], cos)
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    batch = {"points": t(cloud), "pos_contacts": t(contacts), "pos_cos": t(cos),
             "pos_centers": t(centres), "pos_quats": t(quats)}
    model, c2 = _pinned_model()
    # what the model predicts: c1 = p0 and p3, c2 and cos as set by hand
    c1 = cloud[[0, 3]]
    p_centres, p_quats, _ = geometry.contacts_to_grasp(c1, np.repeat(c2.double().numpy()[None], 2, 0),
                                                        np.full(2, 0.3))
    norm = np.asarray(l2g_mod.NORMALIZER)

    def expected(targets):          # p0 -> grasp 1 or 2 (its contact), p3 -> grasp 0 (its c2 end)
        l_centre = np.linalg.norm((p_centres - centres[targets]) / norm, axis=1).mean()
        flip = np.array([geometry.quat_multiply(q, [0, 0, 0, 1]) for q in quats[targets]])
        dot = np.maximum(np.abs((p_quats * quats[targets]).sum(1)), np.abs((p_quats * flip).sum(1)))
        return l_centre, np.arccos(np.clip(dot, 0, 1)).mean()

    cases = {k: expected(v) for k, v in {1: [1, 0], 2: [2, 0]}.items()}
    assert abs(cases[1][1] - cases[2][1]) > 0.05                       # the tie matters
    seen = set()
    for seed in range(12):
        torch.manual_seed(seed)
        out = model.loss(batch)
        got = (out["centre"].item(), out["quat"].item())
        match = [k for k, v in cases.items() if np.allclose(got, v, atol=2e-4)]
        assert len(match) == 1, (got, cases)
        seen.add(match[0])
    assert seen == {1, 2}


# --------------------------------------------------------------------------- training
EXPECTED_KEYS = {"total", "simplification", "projection", "centre", "quat", "bce",
                 "sigma", "cls_accuracy", "cls_recall"}


def test_losses_finite_and_decreasing(batch):
    model = small_model()
    assert model.config["encoder"] == "pointnet" and model.config["w_simp"] == 10.0
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    history = []
    for _ in range(25):
        out = model.loss(batch)
        assert set(out) == EXPECTED_KEYS
        assert all(v.ndim == 0 for v in out.values())
        assert all(torch.isfinite(out[k]) for k in EXPECTED_KEYS - {"cls_recall"})
        assert not out["sigma"].requires_grad
        opt.zero_grad()
        out["total"].backward()
        opt.step()
        history.append({k: v.item() for k, v in out.items()})
    first, last = history[0], history[-1]
    assert last["total"] < 0.8 * first["total"]
    assert last["simplification"] < first["simplification"]
    assert last["sigma"] < first["sigma"]
    assert last["bce"] < first["bce"]
    assert 0.0 <= last["cls_accuracy"] <= 1.0 and 0.0 <= last["cls_recall"] <= 1.0


def test_total_is_the_weighted_sum(batch):
    model = small_model(w_simp=2.0, w_proj=3.0, w_reg=0.5, w_quat=0.2, w_cls=4.0)
    out = model.loss(batch)
    expected = (2.0 * out["simplification"] + 3.0 * out["projection"]
                + 0.5 * (out["centre"] + 0.2 * out["quat"]) + 4.0 * out["bce"])
    torch.testing.assert_close(out["total"], expected)


def test_grasp_loss_gradient_reaches_sampler(batch):
    model = small_model()
    out = model.loss(batch)
    (out["centre"] + model.config["w_quat"] * out["quat"]).backward()
    for p in model.sampler.parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all()
    assert model.sampler[0].weight.grad.abs().sum() > 0
    assert model.sampler[-1].weight.grad.abs().sum() > 0
    assert model.temperature.grad is not None and model.temperature.grad.abs() > 0
    assert model.reg_c2[-1].weight.grad.abs().sum() > 0
    assert model.reg_pool.conv.weight.grad.abs().sum() > 0
    # the grasp loss does not touch the classifier
    assert model.cls_head[0].weight.grad is None


def test_classifier_variant_trains(batch):
    base, variant = small_model(), small_model(classifier_variant=True)
    assert base.cls_grasp_mlp[0].in_features == 4
    assert variant.cls_grasp_mlp[0].in_features == 7
    opt = torch.optim.Adam(variant.parameters(), lr=1e-3)
    bces = []
    for _ in range(40):
        out = variant.loss(batch)
        opt.zero_grad()
        out["bce"].backward()
        opt.step()
        bces.append(out["bce"].item())
    assert bces[-1] < 0.9 * bces[0]


def test_loss_without_positives_or_classifier_grasps(batch):
    model = small_model()
    b = dict(batch, pos_contacts=torch.zeros(0, 2, 3), pos_cos=torch.zeros(0),
             pos_centers=torch.zeros(0, 3), pos_quats=torch.zeros(0, 4),
             cls_contacts=torch.zeros(0, 2, 3), cls_cos=torch.zeros(0), cls_labels=torch.zeros(0))
    out = model.loss(b)
    assert torch.isfinite(out["total"])
    assert out["simplification"].item() == 0 and out["bce"].item() == 0
    out["total"].backward()
    assert model.temperature.grad is not None


def test_loss_accepts_float64_batch(batch):
    model = small_model()
    b64 = {k: v.double() for k, v in batch.items()}
    torch.testing.assert_close(model.loss(b64)["total"], model.loss(batch)["total"])


# --------------------------------------------------------------------------- inference
def check_prediction(pred: dict, cloud: np.ndarray, threshold: float = 0.5) -> None:
    g = len(pred["scores"])
    assert pred["centers"].shape == (g, 3) and pred["quaternions"].shape == (g, 4)
    assert pred["widths"].shape == (g,) and pred["contacts"].shape == (g, 2, 3)
    if g == 0:
        return
    np.testing.assert_allclose(np.linalg.norm(pred["quaternions"], axis=1), 1.0, atol=1e-6)
    assert (pred["widths"] < 0.085).all() and (pred["centers"][:, 2] > 0).all()
    assert (pred["scores"] >= threshold).all()
    assert (np.diff(pred["scores"]) <= 0).all()
    # c1 is a cloud point, no duplicates; the grasp is consistent with its contacts
    d = np.linalg.norm(pred["contacts"][:, 0, None] - cloud[None], axis=-1).min(axis=1)
    assert d.max() < 1e-9
    assert len(np.unique(pred["contacts"][:, 0], axis=0)) == g
    c1, c2, _ = geometry.grasp_to_contacts(pred["centers"], pred["quaternions"], pred["widths"])
    ends = np.stack([c1, c2], axis=1)
    same = np.abs(ends - pred["contacts"]).max(axis=(1, 2))
    swapped = np.abs(ends[:, ::-1] - pred["contacts"]).max(axis=(1, 2))
    assert np.minimum(same, swapped).max() < 1e-6
    assert geometry.approach_from_above(pred["quaternions"]).all()


def test_predict_valid_grasps():
    cloud = make_cloud(400, seed=3)
    model = confident_model()
    pred = model.predict(cloud)
    assert len(pred["scores"]) > 0
    assert len(pred["scores"]) <= model.config["n_samples"]
    check_prediction(pred, cloud)
    assert model.training                                   # mode restored
    # tensors work too, and top_k truncates the sorted list
    top = model.predict(torch.as_tensor(cloud, dtype=torch.float32), top_k=3)
    assert len(top["scores"]) == min(3, len(pred["scores"]))
    np.testing.assert_allclose(top["scores"], pred["scores"][:3], atol=1e-6)


def test_predict_untrained_and_filters():
    cloud = make_cloud(300, seed=4)
    check_prediction(small_model().predict(cloud), cloud)
    none = confident_model(score_threshold=1.1).predict(cloud)
    assert {k: v.shape for k, v in none.items()} == {
        "centers": (0, 3), "quaternions": (0, 4), "widths": (0,), "contacts": (0, 2, 3), "scores": (0,)}
    empty = small_model().predict(np.zeros((0, 3)))
    assert empty["contacts"].shape == (0, 2, 3)
    with pytest.raises(ValueError, match="points_world"):
        small_model().predict(np.zeros((5, 2)))


@pytest.mark.parametrize("variant", [False, True])
def test_score_grasps_gives_the_scores_predict_gives_its_own_grasps(variant):
    cloud = make_cloud(400, seed=5)
    model = confident_model(classifier_variant=variant, score_threshold=0.0)
    with torch.no_grad():
        model.cls_head[-1].bias.zero_()                   # unsaturated scores, spread apart
    pred = model.predict(cloud)
    assert len(pred["scores"]) > 1 and np.ptp(pred["scores"]) > 1e-4
    _, _, cos = geometry.grasp_to_contacts(pred["centers"], pred["quaternions"], pred["widths"])
    np.testing.assert_allclose(model.score_grasps(cloud, pred["contacts"], cos), pred["scores"], atol=1e-6)
    # the score belongs to the grasp: another second contact scores otherwise (by far more
    # than float rounding, although the untrained classifier's scores all lie near 0.5)
    moved = pred["contacts"].copy()
    moved[:, 1] += 0.05
    assert np.abs(model.score_grasps(cloud, moved, cos) - pred["scores"]).max() > 1e-4
    assert model.score_grasps(cloud, np.zeros((0, 2, 3)), np.zeros(0)).shape == (0,)
    with pytest.raises(ValueError, match="contacts"):
        model.score_grasps(cloud, pred["contacts"][:, 0], cos)
    with pytest.raises(ValueError, match="points_world"):
        model.score_grasps(np.zeros((0, 3)), pred["contacts"], cos)


@pytest.mark.parametrize("variant", [False, True])
def test_only_the_classifier_variant_sees_the_first_contact(variant):
    """Same neighbourhood, c2 and pitch, another c1: the variant's logits change (it takes
    c1 as input, Table 5.4), the base model's do not."""
    model = small_model(classifier_variant=variant)
    torch.manual_seed(1)
    nbr = torch.randn(1, 5, model.config["neighbourhood"], 128)
    c1, c2, cos = torch.rand(5, 3) - 0.5, torch.rand(5, 3) - 0.5, torch.rand(5) * 2 - 1
    with torch.no_grad():
        a = model._classify(nbr, c1, c2, cos)
        b = model._classify(nbr, c1 + 0.3, c2, cos)
        c = model._classify(nbr, c1, c2 + 0.3, cos)
    assert (a - c).abs().max() > 1e-4                 # both models see c2
    if variant:
        assert (a - b).abs().max() > 1e-4
    else:
        torch.testing.assert_close(a, b, rtol=0, atol=0)


# --------------------------------------------------------------------------- checkpoints
def test_checkpoint_round_trip(tmp_path, batch):
    model = confident_model(classifier_variant=True, score_threshold=0.0)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(3):
        opt.zero_grad()
        model.loss(batch)["total"].backward()
        opt.step()
    path = save_checkpoint(model, tmp_path / "sub" / "l2g.pt", extra={"epoch": 3, "note": "x"})
    assert path.is_file() and not list(path.parent.glob("*.tmp"))
    loaded, extra = load_checkpoint(path)
    assert extra == {"epoch": 3, "note": "x"}
    assert loaded.config == model.config
    cloud = make_cloud(300, seed=5)
    a, b = model.predict(cloud), loaded.predict(cloud)
    assert len(a["scores"]) > 0
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    raw = torch.load(path, weights_only=True)
    assert raw["kind"] == "l2g"
    loaded2, _ = load_checkpoint(path, expected_config={"encoder": "pointnet", "classifier_variant": True})
    assert loaded2.config["classifier_variant"]


def test_load_model_reads_the_file_once_and_gives_the_same_model(tmp_path, monkeypatch):
    from l2g.train import load_model
    model = confident_model()
    path = save_checkpoint(model, tmp_path / "l2g.pt", extra={"epoch": 1})
    reads = []
    original = torch.load
    monkeypatch.setattr(torch, "load", lambda *a, **k: reads.append(a[0]) or original(*a, **k))
    loaded, extra = load_model(path)
    assert len(reads) == 1 and extra == {"epoch": 1}
    cloud = make_cloud(300, seed=5)
    a, b = model.predict(cloud), loaded.predict(cloud)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_bad_checkpoints(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(ValueError, match="cannot read"):
        load_checkpoint(junk)
    other = tmp_path / "gpnet.pt"
    torch.save({"kind": "gpnet", "config": {}, "state_dict": {}}, other)
    with pytest.raises(ValueError, match="not a l2g checkpoint"):
        load_checkpoint(other)
    plain = tmp_path / "plain.pt"
    torch.save({"a": torch.zeros(2)}, plain)
    with pytest.raises(ValueError, match="not an l2g checkpoint"):
        load_checkpoint(plain)

    good = save_checkpoint(small_model(), tmp_path / "good.pt")
    with pytest.raises(ValueError, match="encoder='pointnet', expected 'deco'"):
        load_checkpoint(good, expected_config={"encoder": "deco"})
    # weights that do not fit the architecture the config describes
    payload = torch.load(good, weights_only=True)
    payload["config"]["n_samples"] = 16
    bad = tmp_path / "bad.pt"
    torch.save(payload, bad)
    with pytest.raises(ValueError, match="weights do not match"):
        load_checkpoint(bad)
    payload["config"]["no_such_option"] = 1
    torch.save(payload, bad)
    with pytest.raises(ValueError, match="invalid l2g config"):
        load_checkpoint(bad)
    with pytest.raises(ValueError, match="expects an L2G model"):
        save_checkpoint(torch.nn.Linear(2, 2), tmp_path / "x.pt")


def test_loss_rejects_inconsistent_batch(batch):
    model = small_model()
    with pytest.raises(ValueError, match="cls_contacts, cls_cos and cls_labels"):
        model.loss(dict(batch, cls_labels=batch["cls_labels"][:-1]))
    with pytest.raises(ValueError, match="pos_contacts, pos_cos"):
        model.loss(dict(batch, pos_cos=batch["pos_cos"][:-1]))


def test_tiny_weights_are_flushed_on_load_and_only_they(tmp_path):
    from l2g.models import checkpoint
    model = small_model()
    tiny = torch.finfo(torch.float32).tiny
    w = model.cls_head[0].weight
    with torch.no_grad():
        # subnormal, subnormal, normal but tiny, tiny; then just above the bound, and small
        w[0, :6] = torch.tensor([tiny / 4, -tiny / 1000, tiny, -5e-31, 2e-30, 1e-12])
    path = save_checkpoint(model, tmp_path / "m.pt")
    loaded, _ = load_checkpoint(path)
    got = loaded.cls_head[0].weight[0, :6].tolist()
    assert got[:4] == [0.0] * 4 and got[4:] == pytest.approx([2e-30, 1e-12])
    for (name, a), b in zip(model.state_dict().items(), loaded.state_dict().values()):
        if name != "cls_head.0.weight":
            assert torch.equal(a, b), name                                 # nothing else moves
    assert checkpoint.flush_tiny_(model) is model and model.cls_head[0].weight[0, 3] == 0
    assert model.cls_head[0].weight[0, 4] != 0


@pytest.mark.parametrize("fusion", ["before_pool", "after_pool"])
def test_grasps_sharing_a_first_contact_are_convolved_once_with_the_same_logits(fusion):
    """_classify_contacts gathers each distinct c1 once: the logits and every gradient are
    those of one neighbourhood per grasp (mutation: rows mapped to the wrong c1)."""
    model = small_model(classifier_fusion=fusion)
    torch.manual_seed(2)
    xyz = torch.rand(200, 3) - 0.5
    point_feats = torch.randn(1, 200, 128, requires_grad=True)
    distinct = xyz[torch.randperm(200)[:6]]
    c1 = distinct[torch.tensor([0, 3, 3, 1, 5, 0, 2, 4, 3])]              # pitches share c1
    c2, cos = torch.rand(9, 3) - 0.5, torch.rand(9) * 2 - 1
    once = model._classify_contacts(c1, c2, cos, xyz, point_feats)
    each = model._classify(model._neighbour_feats(c1, xyz, point_feats), c1, c2, cos)
    torch.testing.assert_close(once, each, rtol=1e-5, atol=1e-5)
    g_once = torch.autograd.grad(once.sum(), [point_feats, model.cls_pool.conv.weight])
    g_each = torch.autograd.grad(each.sum(), [point_feats, model.cls_pool.conv.weight])
    for a, b in zip(g_once, g_each):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
