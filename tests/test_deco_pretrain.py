"""DeCo pretraining: augmentations, pretext losses, training loop, checkpoints, probe."""
import math

import numpy as np
import pytest
import torch

from l2g.models import deco_pretrain as dp
from l2g.models.encoders import build_encoder
from l2g.models.gpnet import GPNet, save_checkpoint

torch.set_num_threads(1)


def tiny_deco(seed=0, **kw):
    torch.manual_seed(seed)
    return build_encoder("deco", width=0.25, dynamic_graph=False, **kw)


def toy_shapes(n_shapes=4, n=200, seed=0):
    """Sphere, cigar, cylinder, cube samples (repeating)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_shapes):
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        if k % 4 == 1:
            u *= [1.0, 0.3, 0.3]
        elif k % 4 == 2:
            u[:, 2] = rng.uniform(-1, 1, n)
            u[:, :2] /= np.linalg.norm(u[:, :2], axis=1, keepdims=True)
        elif k % 4 == 3:
            u = rng.uniform(-1, 1, (n, 3))
        out.append(u.astype(np.float32))
    return out


# ---------------------------------------------------------------------- augmentation


def test_augment_removes_the_points_nearest_a_centroid():
    p = np.random.default_rng(0).normal(size=(2048, 3)).astype(np.float32)
    out = dp.augment_contrastive(p, np.random.default_rng(1), rotate=False, scale_p=0.0,
                                 jitter_sigma=0.0)
    assert out.shape == (1536, 3)
    kept = {tuple(r) for r in out.tolist()}
    removed = np.array([r for r in p.tolist() if tuple(r) not in kept])
    assert len(removed) == 512
    # one of the removed points (the centroid) has exactly the removed ones as its
    # 512 nearest neighbours
    d_kept = lambda c: ((out - c) ** 2).sum(1).min()  # noqa: E731
    d_removed = lambda c: ((removed - c) ** 2).sum(1).max()  # noqa: E731
    assert any(d_removed(c) <= d_kept(c) for c in removed)


def test_augment_rotation_scale_jitter():
    p = np.random.default_rng(0).normal(size=(400, 3)).astype(np.float32)
    rng = np.random.default_rng(2)
    rot = dp.augment_contrastive(p, rng, n_remove=0, scale_p=0.0, jitter_sigma=0.0)
    assert np.allclose(rot[:, 2], p[:, 2], atol=1e-6)  # about the vertical axis
    assert np.allclose(np.linalg.norm(rot[:, :2], axis=1), np.linalg.norm(p[:, :2], axis=1), atol=1e-5)
    assert not np.allclose(rot, p)
    scaled = dp.augment_contrastive(p, rng, n_remove=0, rotate=False, scale_p=1.0, jitter_sigma=0.0)
    s = np.linalg.norm(scaled, axis=1) / np.linalg.norm(p, axis=1)
    assert np.allclose(s, s[0], atol=1e-5) and 0.8 <= s[0] <= 1.25
    jit = dp.augment_contrastive(p, rng, n_remove=0, rotate=False, scale_p=0.0, jitter_sigma=1.0)
    assert np.abs(jit - p).max() <= 0.05 + 1e-6
    # small clouds: at most a quarter is removed; deterministic for a seed
    a = dp.augment_contrastive(p[:100], np.random.default_rng(5))
    b = dp.augment_contrastive(p[:100], np.random.default_rng(5))
    assert a.shape == (75, 3) and np.array_equal(a, b)
    with pytest.raises(ValueError):
        dp.augment_contrastive(p[:, :2], rng)


def test_normalize_unit_sphere():
    q = dp.normalize_unit_sphere(np.random.default_rng(0).uniform(3, 5, (50, 3)))
    assert np.allclose(q.mean(0), 0, atol=1e-6)
    assert math.isclose(np.linalg.norm(q, axis=1).max(), 1.0, rel_tol=1e-6)


# ---------------------------------------------------------------------------- losses


def test_nt_xent_by_hand():
    z1 = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    z2 = torch.tensor([[1.0, 0.1], [0.1, 1.0]])
    t = 0.5
    z = torch.nn.functional.normalize(torch.cat([z1, z2]), dim=1)
    total = 0.0
    for i in range(4):
        pos = (i + 2) % 4
        den = sum(math.exp(float(z[i] @ z[j]) / t) for j in range(4) if j != i)
        total += -math.log(math.exp(float(z[i] @ z[pos]) / t) / den)
    assert math.isclose(float(dp.nt_xent(z1, z2, t)), total / 4, rel_tol=1e-5)
    # SupCon with all-distinct labels is NT-Xent
    assert torch.allclose(dp.nt_xent(z1, z2, t, labels=torch.tensor([3, 7])), dp.nt_xent(z1, z2, t))
    with pytest.raises(ValueError, match="at least 2 shapes"):
        dp.nt_xent(z1[:1], z2[:1])


def test_pretext_losses_reach_their_branches():
    enc = tiny_deco()
    clean = torch.from_numpy(np.stack([dp.normalize_unit_sphere(s[:128]) for s in toy_shapes()]))
    ld = dp.denoising_loss(enc, clean, generator=torch.Generator().manual_seed(0))
    ld.backward()
    assert enc.denoise_head[0].weight.grad.abs().sum() > 0
    assert enc.local_pre.layers[0].weight.grad.abs().sum() > 0
    assert enc.edge_convs[0].lin.weight.grad is None  # denoising trains the local branch only
    enc.zero_grad(set_to_none=True)
    dp.contrastive_loss(enc, clean, clean.flip(1) * 0.9).backward()
    assert enc.projector[0].weight.grad.abs().sum() > 0
    assert enc.edge_convs[0].lin.weight.grad.abs().sum() > 0
    assert enc.local_pre.layers[0].weight.grad is None  # contrast trains the global branch only
    # reproducible noise
    g = lambda: torch.Generator().manual_seed(4)  # noqa: E731
    with torch.no_grad():
        assert dp.denoising_loss(enc, clean, generator=g()) == dp.denoising_loss(enc, clean, generator=g())
    with pytest.raises(ValueError, match="DeCoEncoder"):
        dp.denoising_loss(build_encoder("pointnet", width=0.25), clean)


def test_optimiser_steps_lower_both_losses_on_a_fixed_batch():
    enc = tiny_deco(seed=1)
    shapes = [dp.normalize_unit_sphere(s[:128]) for s in toy_shapes()]
    rng = np.random.default_rng(0)
    clean = torch.from_numpy(np.stack(shapes))
    v1 = torch.from_numpy(np.stack([dp.augment_contrastive(s, rng) for s in shapes]))
    v2 = torch.from_numpy(np.stack([dp.augment_contrastive(s, rng) for s in shapes]))
    opt = torch.optim.Adam(enc.parameters(), lr=1e-3)

    def losses():
        ld = dp.denoising_loss(enc, clean, generator=torch.Generator().manual_seed(0))
        return ld, dp.contrastive_loss(enc, v1, v2)

    with torch.no_grad():
        d0, c0 = losses()
    for _ in range(3):
        opt.zero_grad()
        sum(losses()).backward()
        opt.step()
    with torch.no_grad():
        d1, c1 = losses()
    assert d1 < d0 and c1 < c0


# ------------------------------------------------------------------------- training


def test_two_step_pretraining_lowers_both_losses_and_is_deterministic():
    shapes = toy_shapes()
    logs = []
    enc = tiny_deco()
    h = dp.pretrain(enc, shapes, epochs=2, batch_size=4, n_points=128, seed=0, progress=False,
                    log_callback=lambda e, r: logs.append((e, r)))
    assert len(h["denoise_steps"]) == len(h["contrastive_steps"]) == 2
    assert h["denoise"][1] < h["denoise"][0]
    assert h["contrastive"][1] < h["contrastive"][0]
    assert [e for e, _ in logs] == [0, 1] and logs[1][1]["denoise"] == h["denoise"][1]
    assert not enc.training
    enc2 = tiny_deco()
    h2 = dp.pretrain(enc2, shapes, epochs=2, batch_size=4, n_points=128, seed=0, progress=False)
    assert h2["denoise"] == h["denoise"] and h2["contrastive"] == h["contrastive"]
    for a, b in zip(enc.state_dict().values(), enc2.state_dict().values()):
        assert torch.equal(a, b)


def test_pretrain_batches_labels_and_errors():
    shapes = toy_shapes(5, n=60)
    h = dp.pretrain(tiny_deco(), shapes, epochs=1, batch_size=4, n_points=64, seed=1,
                    progress=False, labels=[0, 1, 2, 3, 0])
    assert len(h["denoise_steps"]) == 1  # a last batch of 1 joins the previous one
    with pytest.raises(ValueError, match="DeCoEncoder"):
        dp.pretrain(build_encoder("pointnet", width=0.25), shapes, epochs=1, progress=False)
    with pytest.raises(ValueError, match="at least 2 shapes"):
        dp.pretrain(tiny_deco(), shapes[:1], epochs=1, progress=False)
    with pytest.raises(ValueError, match="shape"):
        dp.pretrain(tiny_deco(), [np.zeros((10, 2)), np.zeros((10, 3))], epochs=1, progress=False)


# ---------------------------------------------------------------------- checkpoints


@pytest.mark.parametrize("name", ["deco", "pointnet2", "pointnet"])
def test_save_load_round_trip(tmp_path, name):
    torch.manual_seed(0)
    kw = dict(width=0.25, dynamic_graph=False) if name == "deco" else dict(width=0.25)
    enc = build_encoder(name, **kw).eval()
    path = dp.save_encoder(enc, tmp_path / "sub" / "enc.pt")
    assert [p.name for p in path.parent.iterdir()] == ["enc.pt"]  # no temporary left
    back = dp.load_encoder(path)
    assert type(back) is type(enc) and back.config == enc.config
    x = torch.rand(1, 100, 3)
    with torch.no_grad():
        a, b = enc(x), back(x)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        dp.load_encoder(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="cannot read checkpoint"):
        dp.load_encoder(tmp_path / "junk.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an l2g checkpoint"):
        dp.load_encoder(tmp_path / "other.pt")
    gpnet = GPNet(encoder="pointnet", encoder_kwargs={"width": 0.25})
    save_checkpoint(gpnet, tmp_path / "gpnet.pt")
    with pytest.raises(ValueError, match="not an l2g encoder checkpoint"):
        dp.load_encoder(tmp_path / "gpnet.pt")
    path = dp.save_encoder(tiny_deco(), tmp_path / "enc.pt")
    payload = torch.load(path, weights_only=True)
    payload["config"]["width"] = 0.5
    torch.save(payload, tmp_path / "mismatch.pt")
    with pytest.raises(ValueError, match="do not match"):
        dp.load_encoder(tmp_path / "mismatch.pt")


# --------------------------------------------------------------------- linear probe


def test_extract_features_and_linear_probe():
    enc = tiny_deco()
    clouds = [s[: 50 + 10 * i] for i, s in enumerate(toy_shapes(6, n=120))]
    feats = dp.extract_global_features(enc, clouds, unit_sphere=True, n_points=64)
    assert feats.shape == (6, 1152) and np.isfinite(feats).all()
    enc.train()
    dp.extract_global_features(enc, clouds[:1])
    assert enc.training  # mode restored

    rng = np.random.default_rng(0)
    centres = rng.normal(size=(3, 20)) * 3
    y = np.repeat(["a", "b", "c"], 30)
    x = centres[np.repeat(np.arange(3), 30)] + rng.normal(size=(90, 20))
    assert dp.linear_probe(x[::2], y[::2], x[1::2], y[1::2]) == 1.0
    acc = dp.linear_probe(x[::2], rng.permutation(y)[::2], x[1::2], rng.permutation(y)[1::2])
    assert acc < 0.7
    assert dp.linear_probe(x[:4], ["a", "a", "b", "b"], x[4:6], ["z", "z"]) == 0.0


def test_balanced_accuracy_scores_chance_for_one_answer_however_unbalanced():
    truth = np.array(["box"] * 2 + ["cylinder"] * 2 + ["shapenetsem"] * 16)
    # always "shapenetsem": 80 % plain accuracy, chance (1/3) balanced
    assert dp.balanced_accuracy(np.full(20, "shapenetsem"), truth) == pytest.approx(1 / 3)
    assert dp.balanced_accuracy(truth, truth) == 1.0
    right_on_the_few = np.where(truth == "shapenetsem", "box", truth)
    assert dp.balanced_accuracy(right_on_the_few, truth) == pytest.approx(2 / 3)


def test_linear_probe_weights_the_rare_categories():
    """Nine in ten views of one category, features that overlap: unweighted, the classifier
    leans to the common category (0.59 balanced here); weighted, it finds the rare one
    about as often as the overlap allows (0.69 at the best threshold)."""
    rng = np.random.default_rng(0)
    y = np.array(["common"] * 360 + ["rare"] * 40)
    x = rng.normal(size=(400, 4))
    x[y == "rare", 0] += 1.0
    score = dp.linear_probe(x[::2], y[::2], x[1::2], y[1::2])
    assert 0.65 < score < 0.85



def test_the_probe_standardises_with_the_training_half_only():
    """No leak from the test half: the classifier and the standardisation come from the
    training half, so each test view gets the verdict of the side of the training half's
    boundary it lies on, whatever the test half's own mean and spread (one category
    only, a single view, all moved as a whole)."""
    rng = np.random.default_rng(0)
    y_train = np.repeat(["a", "b"], 20)
    x_train = np.where(y_train[:, None] == "a", 0.0, 10.0) + rng.normal(0, 0.3, size=(40, 3))
    b_views = np.array([[9.8, 10.0, 10.2], [10.4, 9.9, 10.1], [10.9, 10.6, 10.3]])
    a_views = np.array([[0.1, -0.2, 0.0], [0.4, 0.3, -0.1]])
    both, labels = np.concatenate([a_views, b_views]), ["a"] * 2 + ["b"] * 3
    assert dp.linear_probe(x_train, y_train, both, labels) == 1.0
    # a test half of one category, near that category's training views: all right
    assert dp.linear_probe(x_train, y_train, b_views, ["b"] * 3) == 1.0
    assert dp.linear_probe(x_train, y_train, a_views, ["a"] * 2) == 1.0
    # lone views between the categories: on a's side of the middle (5) a, on b's side b
    for value, label in ((3.0, "a"), (7.0, "b")):
        assert dp.linear_probe(x_train, y_train, np.full((1, 3), value), [label]) == 1.0, value
    # the test half moved as a whole onto b's side: every view is b
    assert dp.linear_probe(x_train, y_train, both + 10.0, ["b"] * 5) == 1.0
