"""Data-parallel training (l2g.parallel): two spawned replicas average their gradients,
end with the same weights bit for bit, and the lead alone logs and writes."""
import numpy as np
import pytest
import torch
import trimesh

from l2g.data.annotation import annotate
from l2g.data.dataset import ViewDataset
from l2g.data.layout import GPNetData, write_annotations, write_splits, write_view_images
from l2g.data.views import DepthRenderer, camera_poses
from l2g.parallel import run_replicated


def _bench(root):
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


def _train_replica(root, out, views_per_epoch, progress=True, replicas=None):
    """One replica (module level: the other ranks are spawned and import it): train a small
    GPNet, write this rank's final weights, return its history."""
    from l2g.models.gpnet import GPNet
    from l2g.train import train
    torch.set_num_threads(1)
    data = GPNetData(root)
    ds = ViewDataset(data, data.train_shapes, n_points=128, cls_grasps=32, progress=False)
    torch.manual_seed(0)
    model = GPNet(encoder="pointnet2", max_proposals_train=64)
    history = train(model, "gpnet", ds, None, epochs=2, views_per_epoch=views_per_epoch, lr=1e-3,
                    weight_decay=0.0, lr_halve_every=1, seed=0, checkpoint=out / "m.pt", progress=False,
                    replicas=replicas)
    rank = 0 if replicas is None else replicas.rank
    torch.save(model.state_dict(), out / f"rank{rank}.pt")
    return history


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench")
    _bench(root)
    return root


def test_two_replicas_end_with_the_same_weights_and_the_same_seed_gives_the_same_run(bench, tmp_path):
    a, b, alone = tmp_path / "a", tmp_path / "b", tmp_path / "alone"
    for folder in (a, b, alone):
        folder.mkdir()
    history = run_replicated(2, 1, _train_replica, (bench, a, 4))
    lead, other = torch.load(a / "rank0.pt"), torch.load(a / "rank1.pt")
    assert lead.keys() == other.keys() and all(torch.equal(lead[k], other[k]) for k in lead)
    assert len(history) == 2 and (a / "m.pt").is_file() and not (a / "m.pt.resume").exists()
    again = run_replicated(2, 1, _train_replica, (bench, b, 4))
    assert all(torch.equal(lead[k], v) for k, v in torch.load(b / "rank0.pt").items())
    cols = [c for c in history.columns if c not in ("seconds", "elapsed")]   # wall-clock differs
    assert history[cols].equals(again[cols])
    # the weights moved, and not as one process with the same views per epoch moves them
    _train_replica(bench, alone, 4)
    single = torch.load(alone / "rank0.pt")
    assert any(not torch.equal(lead[k], single[k]) for k in lead)
    from l2g.models.gpnet import GPNet
    torch.manual_seed(0)
    start = GPNet(encoder="pointnet2", max_proposals_train=64).state_dict()
    assert any(not torch.equal(lead[k], start[k]) for k in lead)


def test_views_per_epoch_must_split_evenly_over_the_replicas(bench, tmp_path):
    from l2g.parallel import Replicas
    with pytest.raises(ValueError, match=r"views_per_epoch \(3\) must be a multiple of the 2 training processes"):
        _train_replica(bench, tmp_path, 3, replicas=Replicas(0, 2))      # refused before any exchange
