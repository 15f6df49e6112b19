"""The view dataset and the training loop (resume, refusal of a changed run, finite losses)."""
import numpy as np
import pytest
import torch
import trimesh

from l2g.data.annotation import annotate
from l2g.data.dataset import ViewDataset
from l2g.data.layout import GPNetData, write_annotations, write_splits, write_view_images
from l2g.data.views import DepthRenderer, camera_poses, visible_grasps
from l2g.models.l2g import L2G
from l2g.train import train


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench")
    rng = np.random.default_rng(0)
    names = []
    for i, ext in enumerate([(0.04, 0.05, 0.07), (0.05, 0.03, 0.06)]):
        box = trimesh.creation.box(ext)
        box.apply_translation([0, 0, ext[2] / 2])
        name = f"cuboid_{i:03d}"
        write_annotations(root, name, annotate(box, rng, 40))
        pos, quat = camera_poses(3, rng)
        r = DepthRenderer(box)
        write_view_images(root, name, np.stack([r.render(p, q) for p, q in zip(pos, quat)]), pos, quat)
        names.append(name)
    write_splits(root, names, [])
    return GPNetData(root)


def test_examples_put_the_visible_contact_first_and_keep_the_ratio(tiny_data):
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=256, cls_grasps=200,
                     cls_positive_ratio=0.3, progress=False)
    rng = np.random.default_rng(1)
    for i in range(len(ds)):
        ex = ds.example(i, rng)
        cloud = ds.views[i].cloud
        for key in ("pos_contacts", "cls_contacts"):
            c1 = ex[key][:, 0].numpy().astype(float)
            d = np.linalg.norm(c1[:, None] - cloud[None], axis=2).min(axis=1)
            assert d.max() <= 0.0035 + 1e-6
        assert len(ex["cls_labels"]) == 200
        assert ex["cls_labels"].mean().item() == pytest.approx(0.3, abs=0.01)
        assert ex["points"].shape == (256, 3)
        assert (ex["pos_cos"].abs() <= 1).all()


class _TwoGraspData:
    """One shape, one view: grasp 0 has both contacts in the cloud, grasp 1 only its
    contact 1; both succeed."""
    contacts = np.array([[[0.0, 0, 0.03], [0.04, 0, 0.03]], [[0.5, 0.5, 0.5], [0.0, 0.02, 0.03]]])

    def grasps(self, shape):
        n = len(self.contacts)
        return {"contacts": self.contacts, "success": np.ones(n, bool), "cos": np.array([0.2, -0.4]),
                "centers": self.contacts.mean(axis=1), "quats": np.tile([1.0, 0, 0, 0], (n, 1)),
                "widths": np.full(n, 0.04)}

    def num_views(self, shape):
        return 1

    def cloud(self, shape, view):
        filler = np.random.default_rng(0).uniform(-0.02, 0.06, (20, 3)) + [0, 0.1, 0]
        return np.concatenate([self.contacts[0], self.contacts[1, 1:], filler])


def test_a_grasp_with_both_contacts_visible_is_an_example_in_either_orientation():
    ds = ViewDataset(_TwoGraspData(), ["s"], n_points=16, cls_grasps=4, progress=False)
    (view,) = ds.views
    np.testing.assert_array_equal(view.visible, [0, 1, 0])
    np.testing.assert_array_equal(view.swap, [False, True, True])
    ex = ds.example(0, np.random.default_rng(0))
    c = _TwoGraspData.contacts
    np.testing.assert_allclose(ex["pos_contacts"].numpy(), [c[0], c[1, ::-1], c[0, ::-1]], atol=1e-7)
    np.testing.assert_allclose(ex["pos_cos"].numpy(), [0.2, -0.4, 0.2], atol=1e-7)   # pitch unchanged


def _model():
    torch.manual_seed(0)
    return L2G(encoder="pointnet", n_samples=16, neighbourhood=8)


class _Stop(Exception):
    """An interruption (as a killed process would stop the run)."""


def _stop_after_two(history):
    if len(history) == 2:
        raise _Stop


def _interrupt(build, method, ds, checkpoint, **kw):
    """Start a 3-epoch run of a fresh ``build()`` and stop it after its second epoch: its
    resume file stays, and there is no checkpoint yet."""
    with pytest.raises(_Stop):
        train(build(), method, ds, None, epochs=3, checkpoint=checkpoint, on_epoch=_stop_after_two, **kw)
    assert checkpoint.with_name(checkpoint.name + ".resume").is_file() and not checkpoint.exists()


def _straight_and_resumed(build, method, ds, tmp_path, **kw):
    """The histories of a 3-epoch run (``a.pt``) and of the same run interrupted after its
    second epoch and resumed (``b.pt``, whose resume file is then gone)."""
    straight = train(build(), method, ds, None, epochs=3, checkpoint=tmp_path / "a.pt", **kw)
    _interrupt(build, method, ds, tmp_path / "b.pt", **kw)
    resumed = train(build(), method, ds, None, epochs=3, checkpoint=tmp_path / "b.pt", **kw)
    assert (tmp_path / "b.pt").is_file() and not (tmp_path / "b.pt.resume").exists()
    return straight, resumed


def test_training_resumes_and_refuses_a_changed_run(tiny_data, tmp_path):
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    kw = dict(views_per_epoch=3, lr=1e-3, weight_decay=0.0, lr_halve_every=2, seed=0, progress=False)
    straight, resumed = _straight_and_resumed(_model, "l2g", ds, tmp_path, **kw)
    assert np.allclose(straight["train_total"], resumed["train_total"], rtol=1e-5)

    # A resume file of a run with other settings is discarded, not continued.
    _interrupt(_model, "l2g", ds, tmp_path / "c.pt", **kw)
    changed = dict(kw, lr=5e-4)
    history = train(_model(), "l2g", ds, None, epochs=3, checkpoint=tmp_path / "c.pt", **changed)
    assert list(history["epoch"]) == [1, 2, 3]


def test_non_finite_loss_stops_training(tiny_data, tmp_path):
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    model = _model()
    with torch.no_grad():
        model.temperature.fill_(float("nan"))
    with pytest.raises(FloatingPointError, match="non-finite"):
        train(model, "l2g", ds, None, epochs=1, views_per_epoch=2, lr=1e-3, weight_decay=0.0,
              lr_halve_every=1, seed=0, checkpoint=tmp_path / "n.pt", progress=False)


def _gpnet():
    from l2g.models.gpnet import GPNet
    torch.manual_seed(0)
    return GPNet(encoder="pointnet", local_k=8, max_proposals_train=64, cls_grasps=32,
                 chunk_size=256, head_width=0.25, seed=3)


def test_gpnet_resume_equals_an_uninterrupted_run(tiny_data, tmp_path, monkeypatch):
    """GPNet draws its targets from its own generator: the resume state carries it."""
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    kw = dict(views_per_epoch=2, lr=1e-3, weight_decay=0.0, lr_halve_every=2, seed=0, progress=False)
    straight, resumed = _straight_and_resumed(_gpnet, "gpnet", ds, tmp_path, **kw)
    for col in ("train_total", "train_proposal", "train_grasp", "train_offset"):
        np.testing.assert_allclose(straight[col], resumed[col], rtol=1e-5)
    from l2g.models.gpnet import GPNet, load_checkpoint
    a, _ = load_checkpoint(tmp_path / "a.pt")
    b, _ = load_checkpoint(tmp_path / "b.pt")
    for (k, v), (_, w) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.allclose(v, w, atol=1e-6), k
    # the generator matters: resuming with a fresh one gives another run
    _interrupt(_gpnet, "gpnet", ds, tmp_path / "c.pt", **kw)
    monkeypatch.setattr(GPNet, "set_rng_state", lambda self, state: None)
    fresh = train(_gpnet(), "gpnet", ds, None, epochs=3, checkpoint=tmp_path / "c.pt", **kw)
    assert not np.allclose(straight["train_total"], fresh["train_total"], rtol=1e-5)


def test_gpnet_validation_leaves_the_training_draws_alone(tiny_data, tmp_path):
    """Validating (any objects) must not consume GPNet's target generator, and draws the
    same targets every epoch."""
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    val = ViewDataset(tiny_data, tiny_data.train_shapes[:1], n_points=128, cls_grasps=32, progress=False)
    kw = dict(epochs=2, views_per_epoch=2, lr=0.0, weight_decay=0.0, lr_halve_every=2, seed=0,
              progress=False)
    alone = train(_gpnet(), "gpnet", ds, None, checkpoint=tmp_path / "a.pt", **kw)
    validated = train(_gpnet(), "gpnet", ds, val, checkpoint=tmp_path / "b.pt", **kw)
    np.testing.assert_allclose(alone["train_total"], validated["train_total"], rtol=1e-6)
    # lr 0: the weights never change, so a fixed validation draw gives the same losses
    np.testing.assert_allclose(validated["val_total"].iloc[0], validated["val_total"].iloc[1], rtol=1e-6)


def test_validation_every_few_epochs_changes_nothing_trained(tiny_data, tmp_path):
    """`val_every` thins the validation points (always keeping the last epoch's) and
    leaves the training itself, losses and weights, exactly as with every-epoch validation."""
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    val = ViewDataset(tiny_data, tiny_data.train_shapes[:1], n_points=128, cls_grasps=32, progress=False)
    kw = dict(epochs=5, views_per_epoch=2, lr=1e-3, weight_decay=0.0, lr_halve_every=2, seed=0,
              progress=False)
    every, sparse = _model(), _model()
    h1 = train(every, "l2g", ds, val, checkpoint=tmp_path / "a.pt", **kw)
    h2 = train(sparse, "l2g", ds, val, checkpoint=tmp_path / "b.pt", val_every=2, **kw)
    assert h1["val_total"].notna().all()
    assert h2["val_total"].notna().tolist() == [False, True, False, True, True]
    np.testing.assert_array_equal(h1["train_total"], h2["train_total"])
    np.testing.assert_array_equal(h1["val_total"][[1, 3, 4]], h2["val_total"][[1, 3, 4]])
    for (k, v), w in zip(every.state_dict().items(), sparse.state_dict().values()):
        assert torch.equal(v, w), k


def test_temperature_has_its_own_clock(tiny_data, tmp_path):
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    kw = dict(views_per_epoch=3, weight_decay=0.0, lr_halve_every=1, seed=0, progress=False)
    fast = _model()
    train(fast, "l2g", ds, None, epochs=2, lr=1e-5, temperature_lr=5e-2,
          checkpoint=tmp_path / "t.pt", **kw)
    slow = _model()
    train(slow, "l2g", ds, None, epochs=2, lr=1e-5, checkpoint=tmp_path / "s.pt", **kw)
    # six Adam steps move t by about six times its rate
    assert 1.0 - fast.temperature.item() > 0.15 and 1.0 - slow.temperature.item() < 1e-3


def test_learning_rate_halves_on_schedule_but_the_temperature_keeps_its_rate(tiny_data, tmp_path, monkeypatch):
    """lr halved every 2 epochs (history["lr"]); the temperature's group keeps its own rate
    and has no weight decay, while the rest decays."""
    import l2g.train as T
    built = []
    original = T._optimizer
    monkeypatch.setattr(T, "_optimizer", lambda *a, **k: built.append(original(*a, **k)) or built[-1])
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    model = _model()
    history = train(model, "l2g", ds, None, epochs=4, views_per_epoch=1, lr=1e-3, weight_decay=1e-4,
                    lr_halve_every=2, seed=0, temperature_lr=2e-2, checkpoint=tmp_path / "lr.pt",
                    progress=False)
    assert history["lr"].tolist() == pytest.approx([1e-3, 1e-3, 5e-4, 5e-4])
    (optimizer, groups), = built
    rest, temp = optimizer.param_groups
    assert groups == 2 and temp["params"] == [model.temperature]
    assert temp["lr"] == pytest.approx(2e-2) and temp["weight_decay"] == 0.0
    assert rest["lr"] == pytest.approx(2.5e-4) and rest["weight_decay"] == 1e-4


def test_device_auto():
    from l2g.train import resolve_device
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu").type == "cpu"
    with pytest.raises(ValueError, match="auto, cpu or cuda"):
        resolve_device("tpu")


def test_the_step_schedule_halves_per_epoch_and_the_cosine_one_warms_up_then_anneals_to_its_floor():
    from l2g.train import lr_factor
    step = [lr_factor(s, 10, 6, "step", lr_halve_every=2) for s in range(60)]
    assert step == [1.0] * 20 + [0.5] * 20 + [0.25] * 20
    cos = np.array([lr_factor(s, 10, 10, "cosine", warmup=0.1, final_ratio=0.01) for s in range(100)])
    assert cos[:10] == pytest.approx(np.arange(1, 11) / 10)          # linear warm-up over 10 steps
    assert cos[10] == pytest.approx(1.0) and cos[-1] == pytest.approx(0.01)
    assert np.all(np.diff(cos[10:]) < 0)                              # then strictly decreasing
    assert cos[10 + 45] == pytest.approx(0.01 + 0.99 * 0.5 * (1 + np.cos(np.pi * 45 / 89)))
    assert lr_factor(0, 10, 10, "cosine") == 1.0                      # no warm-up: the full rate at once
    with pytest.raises(ValueError, match="step or cosine"):
        lr_factor(0, 10, 10, "linear")


def test_training_follows_the_cosine_schedule_step_by_step(tiny_data, tmp_path, monkeypatch):
    """Each optimizer step uses the schedule's rate of that step (the history keeps each
    epoch's first), and the temperature keeps its own rate throughout."""
    import l2g.train as T
    seen = []
    original = torch.optim.Adam.step

    def spy(self, *a, **k):
        seen.append([g["lr"] for g in self.param_groups])
        return original(self, *a, **k)

    monkeypatch.setattr(torch.optim.Adam, "step", spy)
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    history = train(_model(), "l2g", ds, None, epochs=4, views_per_epoch=3, lr=1e-3, weight_decay=0.0,
                    lr_halve_every=1, seed=0, temperature_lr=2e-2, checkpoint=tmp_path / "c.pt",
                    progress=False, schedule="cosine", warmup=0.25, lr_final=1e-5)
    expected = [1e-3 * T.lr_factor(s, 3, 4, "cosine", 1, 0.25, 1e-2) for s in range(12)]
    assert [main for main, _ in seen] == pytest.approx(expected)
    assert [temp for _, temp in seen] == pytest.approx([2e-2] * 12)
    assert history["lr"].tolist() == pytest.approx(expected[::3])
    assert expected[-1] == pytest.approx(1e-5)
    _, extra = T.load_model(tmp_path / "c.pt")       # the history's rates are plain floats: it loads
    assert [r["lr"] for r in extra["history"]] == pytest.approx(expected[::3])


def test_gpnet_can_train_with_sgd_and_momentum_as_its_original(tiny_data, tmp_path, monkeypatch):
    import l2g.train as T
    from l2g.models.gpnet import GPNet
    built = []
    original = T._optimizer
    monkeypatch.setattr(T, "_optimizer", lambda *a, **k: built.append(original(*a, **k)) or built[-1])
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    torch.manual_seed(0)
    model = GPNet(encoder="pointnet2", max_proposals_train=64)
    before = [p.detach().clone() for p in model.parameters()]
    train(model, "gpnet", ds, None, epochs=1, views_per_epoch=2, lr=1e-2, weight_decay=1e-4, lr_halve_every=1,
          seed=0, checkpoint=tmp_path / "g.pt", progress=False, optimizer="sgd", momentum=0.9)
    (opt, groups), = built
    assert isinstance(opt, torch.optim.SGD) and groups == 1
    assert opt.param_groups[0]["momentum"] == 0.9 and opt.param_groups[0]["weight_decay"] == 1e-4
    assert any(not torch.equal(a, b) for a, b in zip(before, model.parameters()))
    with pytest.raises(ValueError, match="adam, sgd"):
        original(model, 1e-3, 0.0, None, "rmsprop")


def test_the_pipeline_optimises_each_method_as_params_say():
    from pathlib import Path
    from l2g.config import load_params
    from l2g.train import epoch_rates, optimisation
    root = Path(__file__).resolve().parents[1]
    p = load_params(root / "params.yaml", scale="default",
                    overrides={"gpnet.optimizer": "sgd", "train.schedule": "cosine"})
    g, l = optimisation(p, "gpnet"), optimisation(p, "l2g")
    assert (g["optimizer"], g["momentum"], l["optimizer"]) == ("sgd", p.gpnet.momentum, "adam")
    assert (g["epochs"], l["epochs"]) == (p.train.epochs, p.train.epochs * p.l2g.epochs_factor)
    rates = epoch_rates(p, "l2g")
    assert len(rates) == l["epochs"] and rates[0] < p.train.lr and rates.max() <= p.train.lr
    assert rates[-1] == pytest.approx(p.train.lr_final, rel=0.5)   # the last epoch's first step, near the floor


def test_tiny_weights_of_a_dead_unit_are_zero_after_every_step(tiny_data, tmp_path, monkeypatch):
    """Weight decay leaves an unused unit's weights tiny but not zero; they would make the
    CPU's matrix products slow (l2g.models.checkpoint.flush_tiny_), so every step zeroes them."""
    from l2g.models import checkpoint
    ds = ViewDataset(tiny_data, tiny_data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    kw = dict(epochs=1, views_per_epoch=3, lr=1e-3, weight_decay=1e-4, lr_halve_every=1, seed=0, progress=False)

    def with_a_dead_unit():
        model = _model()
        with torch.no_grad():
            model.cls_head[0].weight[0] = 1e-35          # tiny weights ...
            model.cls_head[0].bias[0] = -100.0           # ... of a unit that ReLU keeps at 0
        return model

    calls = []
    flush = checkpoint.flush_tiny_
    monkeypatch.setattr(checkpoint, "flush_tiny_", lambda m: calls.append(1) or flush(m))
    flushed = with_a_dead_unit()
    train(flushed, "l2g", ds, None, checkpoint=tmp_path / "a.pt", **kw)
    assert len(calls) == 3                                # once per optimizer step
    assert (flushed.cls_head[0].weight[0] == 0).all()

    monkeypatch.setattr(checkpoint, "flush_tiny_", lambda m: m)
    kept = with_a_dead_unit()
    train(kept, "l2g", ds, None, checkpoint=tmp_path / "b.pt", **kw)
    row = kept.cls_head[0].weight[0].abs()
    assert ((row > 0) & (row < 1e-30)).all()              # what the flush removes
