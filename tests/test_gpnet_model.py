"""GPNet baseline: anchors, proposals, targets, NMS, loss, predict and checkpoints."""
import math

import numpy as np
import pytest
import torch

from l2g import geometry as g
from l2g.data.views import visible_grasps
from l2g.models.gpnet import (GPNet, grasp_nms, load_checkpoint, make_anchors,
                              make_proposals, proposal_labels, save_checkpoint)
from l2g.models.gpnet import inference, losses, targets
from l2g.models.gpnet.proposals import _chunked_min_dist, _grid, _pairs_within, training_anchors

SMALL = dict(encoder="pointnet", local_k=16, max_proposals_train=256, cls_grasps=64,
             chunk_size=512, head_width=0.25)


def cylinder_view(n=300, n_grasps=400, seed=0):
    """Visible half of a 7 cm cylinder (r 3.5 cm) and horizontal grasps across it."""
    rng = np.random.default_rng(seed)
    th = rng.uniform(-np.pi / 2, np.pi / 2, n)
    pts = np.stack([0.035 * np.cos(th), 0.035 * np.sin(th), rng.uniform(0.003, 0.07, n)], 1)
    a = rng.uniform(0, np.pi, n_grasps)
    z = rng.uniform(0.015, 0.065, n_grasps)
    c1 = np.stack([0.035 * np.sin(a), -0.035 * np.cos(a), z], 1)
    c2 = np.stack([-c1[:, 0], -c1[:, 1], z], 1)
    cos = rng.uniform(-1, 1, n_grasps)
    centres, quats, widths = g.contacts_to_grasp(c1, c2, cos)
    labels = (np.abs(cos) < 0.5).astype(np.float32)
    batch = {"points": torch.tensor(pts, dtype=torch.float32),
             "gt_centers": torch.tensor(centres, dtype=torch.float32),
             "gt_quats": torch.tensor(quats, dtype=torch.float32),
             "gt_widths": torch.tensor(widths, dtype=torch.float32),
             "gt_labels": torch.tensor(labels)}
    return pts, batch


def open_gates(model: GPNet) -> GPNet:
    """Let every proposal and grasp of an untrained model through both classifiers."""
    with torch.no_grad():
        model.prop_head[-1][-1].bias.fill_(20.0)
        model.cls_head[-1][-1].bias.fill_(20.0)
    return model


# --------------------------------------------------------------------------- anchors, proposals
def test_anchors_cropped_to_box():
    box = np.array([[-0.03, -0.02, 0.005], [0.03, 0.02, 0.05]])
    pts = np.random.default_rng(0).uniform(box[0], box[1], (50, 3))
    pts[:2] = box                                         # the box corners are in the cloud
    a = make_anchors(pts).numpy()
    # cell centres at +-0.011, +-0.033, ... in x, y and 0.011, 0.033, ... in z
    assert a.shape == (8, 3)
    assert np.allclose(np.unique(np.round(a[:, 0], 6)), [-0.011, 0.011])
    assert np.allclose(np.unique(np.round(a[:, 1], 6)), [-0.011, 0.011])
    assert np.allclose(np.unique(np.round(a[:, 2], 6)), [0.011, 0.033])
    # an axis thinner than a pitch is widened by one pitch each side
    flat = pts.copy()
    flat[:, 2] = np.linspace(0.02, 0.03, len(flat))
    assert np.allclose(np.unique(np.round(make_anchors(flat).numpy()[:, 2], 6)), [0.011, 0.033])


def test_anchor_cap_keeps_nearest_to_cloud():
    rng = np.random.default_rng(1)
    pts = np.concatenate([rng.uniform([-0.11, -0.11, 0], [0.11, 0.11, 0.22], (4, 3)),
                          [[-0.11, -0.11, 0.0], [0.11, 0.11, 0.22]]])
    grid = make_anchors(pts, max_anchors=10 ** 6).numpy()
    assert len(grid) == 1000
    a = make_anchors(pts, max_anchors=400).numpy()
    assert len(a) == 400
    d_all = np.linalg.norm(grid[:, None] - pts[None], axis=-1).min(1)
    kept = (np.abs(grid[:, None] - a[None]).sum(-1) < 1e-7).any(1)
    assert kept.sum() == 400
    assert d_all[kept].max() <= d_all[~kept].min() + 1e-6



def test_the_nearest_point_distance_looks_at_every_chunk_of_the_cloud():
    """make_anchors' distance of each anchor to the cloud, chunked over the points: the
    nearest point may lie in any chunk (here chunks of 2 points, the nearest ones last)."""
    queries = torch.tensor([[0.0, 0, 0], [1.0, 0, 0]])
    points = torch.tensor([[5.0, 0, 0]] * 8 + [[0.0, 0, 0.5], [1.0, 0.25, 0]])
    got = _chunked_min_dist(queries, points, chunk=2)
    torch.testing.assert_close(got, torch.cdist(queries, points).min(1).values)
    torch.testing.assert_close(got, torch.tensor([0.5, 0.25]))

def test_proposals_are_all_pairs_within_gate():
    rng = np.random.default_rng(2)
    pts = rng.uniform([-0.04, -0.04, 0.0], [0.04, 0.04, 0.08], (120, 3))
    anchors = make_anchors(pts).numpy()
    ci, ai = (x.numpy() for x in make_proposals(pts, anchors, gate=0.075))
    d = np.linalg.norm(pts[:, None].astype(np.float32) - anchors[None], axis=-1)
    expected = set(zip(*np.nonzero(d < 0.075)))
    got = set(zip(ci.tolist(), ai.tolist()))
    assert len(got) == len(ci) and got == expected
    assert (np.linalg.norm(pts[ci] - anchors[ai], axis=-1) < 0.075 + 1e-6).all()


def test_the_default_anchor_cap_is_gpnet_s_400_and_the_box_may_differ_from_the_cloud():
    """Anchors lie in the box of ``box_points`` when it is given (the training views' box of
    cloud and contacts), and at most 400 are kept by default, the nearest to the cloud."""
    full = np.array([[-0.11, -0.11, 0.0], [0.11, 0.11, 0.22]])
    assert len(make_anchors(full, max_anchors=10 ** 6)) == 1000
    assert len(make_anchors(full)) == 400
    pts = np.array([[0.0, 0.0, 0.011], [0.02, 0.02, 0.03]])
    box = np.array([[-0.05, -0.05, 0.0], [0.05, 0.05, 0.1]])
    a = make_anchors(pts, box_points=box).numpy()
    assert len(a) == 4 * 4 * 5 and a.dtype == np.float32   # cells +-0.011, +-0.033; z 0.011 to 0.099
    assert (a.min(0) > box[0]).all() and (a.max(0) < box[1]).all()
    assert len(make_anchors(pts)) == 3 * 3 * 2                    # its own box, each axis widened


def test_an_empty_cloud_or_box_has_no_anchors_and_one_point_has_the_cells_around_it():
    box = np.array([[-0.05, -0.05, 0.0], [0.05, 0.05, 0.1]])
    none = np.zeros((0, 3))
    for pts, box_points in [(none, None), (none, box), (box, none)]:
        a = make_anchors(pts, box_points=box_points)
        assert a.shape == (0, 3) and a.dtype == torch.float32
    # one point: every axis is thinner than a pitch, so widened by a pitch each side
    one = make_anchors(np.array([[0.0, 0.0, 0.022]])).numpy()
    assert np.allclose(np.unique(np.round(one, 6), axis=0),
                       [[x, y, z] for x in (-0.011, 0.011) for y in (-0.011, 0.011)
                        for z in (0.011, 0.033)])


@pytest.mark.parametrize("shape", [(5, 2), (1, 5, 3), (5,)])
@pytest.mark.parametrize("which", ["points", "box_points"])
def test_anchors_refuse_points_that_are_not_n_by_3(shape, which):
    good, bad = np.zeros((5, 3)), np.zeros(shape)
    args = dict(points=bad, box_points=good) if which == "points" else dict(points=good, box_points=bad)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        make_anchors(**args)


def test_the_grid_is_its_cell_centres_rounded_once_to_float32():
    grid = _grid(10, 0.022)
    axis = (np.arange(10) + 0.5) * 0.022
    exact = np.stack(np.meshgrid(axis - 0.11, axis - 0.11, axis, indexing="ij"), -1).reshape(-1, 3)
    assert grid.dtype == torch.float32
    assert np.array_equal(grid.numpy(), exact.astype(np.float32))


def test_a_cell_on_the_box_edge_is_inside_and_an_axis_one_pitch_wide_is_not_widened():
    """Cells of pitch 0.25 (exact in binary) over a 4 x 4 x 4 grid: centres -0.375, -0.125,
    0.125, 0.375 in x and y, 0.125 ... 0.875 in z.  A box whose corners are cell centres keeps
    those cells, in float64 input too; an extent of exactly one pitch is not "below a pitch"."""
    box = np.array([[-0.125, -0.125, 0.125], [0.125, 0.125, 0.375]])     # one pitch on each axis
    a = make_anchors(box, grid_size=4, grid_pitch=0.25).numpy()
    assert sorted(map(tuple, a.tolist())) == [(x, y, z) for x in (-0.125, 0.125)
                                              for y in (-0.125, 0.125) for z in (0.125, 0.375)]
    # the training anchors: those cells once, and the cells drawn outside are outside the box
    rng = np.random.default_rng(0)
    t = training_anchors(box, box, 4, 0.25, 400, 64 - 8, rng)
    assert len(t) == 64 and len(np.unique(t, axis=0)) == 64 and t.dtype == np.float64
    # the default grid, whose centres are not exact in binary: a box given in float64 (as a
    # view's points are) with corners on cell centres keeps those cells, in the box or outside
    box = np.array([[-0.011, -0.011, 0.011], [0.011, 0.011, 0.033]])
    a = make_anchors(box).numpy()
    assert np.allclose(np.unique(np.round(a, 6), axis=0),
                       [[x, y, z] for x in (-0.011, 0.011) for y in (-0.011, 0.011)
                        for z in (0.011, 0.033)])
    t = training_anchors(box, box, 10, 0.022, 400, 1000 - 8, np.random.default_rng(0))
    assert len(t) == 1000 and len(np.unique(t, axis=0)) == 1000


def test_the_outside_cells_are_distinct_and_the_training_cap_is_the_one_given():
    box = np.array([[-0.1, -0.1, 0.0], [0.1, 0.1, 0.2]])    # 8 x 8 x 9 cells inside, 424 outside
    for seed in range(3):
        t = training_anchors(box, box, 10, 0.022, 1000, 424, np.random.default_rng(seed))
        assert len(t) == 1000 and len(np.unique(t, axis=0)) == 1000
        assert np.array_equal(np.sort(t, axis=0), np.sort(_grid(10, 0.022).numpy(), axis=0))
    capped = training_anchors(box, box, 10, 0.022, 20, 5, np.random.default_rng(0))
    assert len(capped) == 20 + 5


def test_the_anchor_cap_breaks_distance_ties_by_grid_order():
    """A point at the grid's centre axis: the four cells around it in x, y are equally near.
    A cap of 2 keeps the first two of them in grid order."""
    pts = np.array([[0.0, 0.0, 0.011]])
    box = np.array([[-0.1, -0.1, 0.0], [0.1, 0.1, 0.2]])
    near = make_anchors(pts, box_points=box, max_anchors=4).numpy()
    assert np.allclose(np.round(near, 6), [[-0.011, -0.011, 0.011], [-0.011, 0.011, 0.011],
                                           [0.011, -0.011, 0.011], [0.011, 0.011, 0.011]])
    for cap in (1, 2, 3):
        assert np.array_equal(make_anchors(pts, box_points=box, max_anchors=cap).numpy(), near[:cap])


def test_a_query_on_a_cloud_point_is_at_distance_zero():
    """Exact distances (not the matrix-product form, whose rounding leaves ~1e-4 m on points
    this close), on a cloud large enough for torch to choose that form by default."""
    pts = torch.as_tensor(np.random.default_rng(3).uniform(-0.1, 0.1, (500, 3)), dtype=torch.float32)
    assert (_chunked_min_dist(pts[::7] + 0, pts) == 0).all()


def test_proposals_in_chunks_float64_anchors_and_the_default_gate():
    """The pairs do not depend on the chunk size or on the anchors' float type, the gate is
    GPNet's 0.075 m by default, and it is strict (exactly on it is no proposal)."""
    rng = np.random.default_rng(4)
    pts = rng.uniform([-0.04, -0.04, 0.0], [0.04, 0.04, 0.08], (100, 3))
    anchors = make_anchors(pts).numpy()
    whole = [x.numpy() for x in make_proposals(pts, anchors)]
    assert np.array_equal(np.stack(whole), np.stack([x.numpy() for x in make_proposals(pts, anchors, gate=0.075)]))
    assert not np.array_equal(np.stack(whole), np.stack([x.numpy() for x in make_proposals(pts, anchors, gate=0.1)]))
    for chunk in (7, 64):
        got = [x.numpy() for x in make_proposals(pts, anchors, chunk=chunk)]
        assert all(np.array_equal(w, x) for w, x in zip(whole, got))
    got = [x.numpy() for x in make_proposals(pts, anchors.astype(np.float64))]
    assert all(np.array_equal(w, x) for w, x in zip(whole, got))
    # strict: a point exactly 2**-4 m from an anchor, with that gate
    ci, ai = make_proposals(np.array([[0.0625, 0, 0], [0.03125, 0, 0]]), np.zeros((1, 3)), gate=0.0625)
    assert ci.tolist() == [1] and ai.tolist() == [0]


def test_an_empty_cloud_has_no_proposals():
    ci, ai = make_proposals(np.zeros((0, 3)), np.zeros((4, 3)))
    assert ci.shape == ai.shape == (0,) and ci.dtype == ai.dtype == torch.long


def test_pairs_within_a_radius_are_strict_chunked_and_empty_without_grasps():
    a = np.array([[0.0, 0, 0], [0.25, 0, 0], [0.5, 0, 0], [2.0, 0, 0]])
    b = np.array([[0.0, 0, 0], [0.5, 0, 0]])
    for chunk in (1, 3, 4096):
        i, j, d = _pairs_within(a, b, 0.25, chunk=chunk)
        assert list(zip(i.tolist(), j.tolist())) == [(0, 0), (2, 1)]   # 0.25 away is not within
        assert np.array_equal(d, [0.0, 0.0])
    i, j, d = _pairs_within(np.zeros((0, 3)), b, 0.25)
    assert i.shape == j.shape == d.shape == (0,)
    assert i.dtype == j.dtype == np.int64 and d.dtype == np.float64


def test_labels_of_a_view_without_visible_grasps_and_of_a_single_anchor():
    empty = proposal_labels(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, bool),
                            np.zeros((3, 3)), 0.1)
    for key in ("positive", "negative", "contacts", "keys", "pair_grasp", "pair_key"):
        assert empty[key].shape == (0,) and empty[key].dtype.kind == "i", key
    assert empty["positive_ok"].shape == (0,)
    # one anchor: a proposal's key is its point's index
    one = proposal_labels(np.array([3, 5]), np.array([[0.05, 0, 0], [1.0, 0, 0]]),
                          np.array([True, False]), np.zeros((1, 3)), 0.1)
    assert one["positive"].tolist() == [3] and one["negative"].tolist() == [5]


def test_training_targets_follow_the_gpnet_scheme():
    pts, batch = cylinder_view()
    model = GPNet(**SMALL)
    t = model._targets(pts, batch)
    anchors = t["anchors"]
    a1, a2, _ = g.grasp_to_contacts(batch["gt_centers"].numpy(), batch["gt_quats"].numpy(),
                                    batch["gt_widths"].numpy())
    centres = batch["gt_centers"].numpy().astype(np.float64)
    d1 = np.linalg.norm(a1[:, None] - pts[None], axis=-1)
    d2 = np.linalg.norm(a2[:, None] - pts[None], axis=-1)
    # views.visible_grasps: contact 0 when it is within 3.5 mm, else contact 1
    near = np.where((d1.min(1) <= 0.0035)[:, None], d1, d2)
    contact_pt = near.argmin(1)
    visible = near.min(1) <= 0.0035
    assert visible.any() and t["prop_label"].sum() > 0 and (t["prop_label"] == 0).sum() > 0
    for c, a, lab in zip(t["prop_contact"], t["prop_anchor"], t["prop_label"]):
        mine = visible & (contact_pt == c)
        assert mine.any()                                 # every training contact has a grasp
        close = np.linalg.norm(centres[mine] - anchors[a], axis=-1) < 0.038
        assert close.any() == bool(lab)
    # the anchors: the cells in the box of the cloud and the contacts, then 50 cells outside it
    box = np.concatenate([pts, a1, a2])
    in_box = make_anchors(pts, box_points=box).numpy()
    assert np.array_equal(anchors[:len(in_box)], in_box) and len(anchors) == len(in_box) + 50
    lo, hi = box.min(0), box.max(0)
    assert not ((anchors[len(in_box):] >= lo) & (anchors[len(in_box):] <= hi)).all(1).any()
    # negatives pair contacts with any anchor, far ones and outside ones included (not gated)
    neg = t["prop_label"] == 0
    far = np.linalg.norm(pts[t["prop_contact"][neg]] - anchors[t["prop_anchor"][neg]], axis=-1)
    assert (far > 0.075).any() and (t["prop_anchor"][neg] >= len(in_box)).any()
    # offsets point from the anchor to a successful centre on that contact
    ok = batch["gt_labels"].numpy() > 0.5
    target = anchors[t["reg_anchor"]] + 0.038 * t["reg_offset"]
    for c, a, x in zip(t["reg_contact"], t["reg_anchor"], target):
        mine = visible & ok & (contact_pt == c)
        assert np.linalg.norm(centres[mine] - x, axis=-1).min() < 1e-5
        # ... the nearest one to the anchor
        to_anchor = np.linalg.norm(centres[mine] - anchors[a], axis=-1)
        assert np.linalg.norm(x - anchors[a]) == pytest.approx(to_anchor.min(), abs=1e-6)
    assert len(t["reg_contact"]) > 0
    # angle targets: the pitch cosines of every successful grasp on that contact with that centre
    cos = g.grasp_to_contacts(centres, batch["gt_quats"].numpy(), batch["gt_widths"].numpy())[2]
    for r, (c, x) in enumerate(zip(t["reg_contact"], target)):
        mine = visible & ok & (contact_pt == c) & (np.linalg.norm(centres - x, axis=-1) < 1e-5)
        np.testing.assert_allclose(np.sort(t["ang_cos"][t["ang_row"] == r]), np.sort(cos[mine]),
                                   atol=1e-6)
    assert 0.3 * 0.9 < t["cls_label"].mean() < 0.3 * 1.1


@pytest.mark.parametrize("label", ["candidate", "success"])
def test_proposal_label_counts_candidates_or_only_successful_grasps(label):
    """A positive proposal has a visible grasp centre of its contact within 38 mm of its
    anchor: any annotated candidate (GPNet's default), or a successful one only."""
    pts, batch = cylinder_view()
    t = GPNet(**SMALL, proposal_label=label)._targets(pts, batch)
    a1, a2, _ = g.grasp_to_contacts(batch["gt_centers"].numpy(), batch["gt_quats"].numpy(),
                                    batch["gt_widths"].numpy())
    idx, swap, _, point = visible_grasps(pts, np.stack([a1, a2], 1), details=True)
    centres, ok = batch["gt_centers"].numpy()[idx], batch["gt_labels"].numpy()[idx] > 0.5
    only_failed = 0
    for c, a in zip(t["prop_contact"][t["prop_label"] == 1], t["prop_anchor"][t["prop_label"] == 1]):
        near = (point == c) & (np.linalg.norm(centres - t["anchors"][a], axis=-1) < 0.038)
        assert near.any()
        only_failed += not (near & ok).any()
    assert (only_failed > 0) == (label == "candidate")


def test_proposal_labels_on_a_hand_computed_view():
    """Point 3 has a failed grasp centred near anchor 0 and a successful one near anchor 1;
    point 5 a successful grasp near no anchor. Keys are point * 2 + anchor."""
    anchors = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    point = np.array([3, 3, 5])
    centres = np.array([[0.05, 0, 0], [1.0, 0, 0.05], [5.0, 5, 5]])
    ok = np.array([False, True, True])
    cand = proposal_labels(point, centres, ok, anchors, 0.1)
    assert cand["positive"].tolist() == [6, 7] and cand["positive_ok"].tolist() == [False, True]
    assert cand["negative"].tolist() == [10, 11]          # point 5 with either anchor
    succ = proposal_labels(point, centres, ok, anchors, 0.1, label="success")
    assert succ["positive"].tolist() == [7] and succ["negative"].tolist() == [6, 10, 11]


@pytest.mark.parametrize("order", ["failed first", "successful first"])
def test_a_proposal_with_a_failed_and_a_successful_grasp_is_positive_whatever_their_order(order):
    """Point 3 and anchor 0 (key 6) match a failed and a successful grasp, point 4 and anchor 1
    (key 9) two successful ones and a failed one, point 5 and anchor 0 (key 10) only failed ones:
    keys 6 and 9 have a successful grasp (positive, also with label="success"), key 10 none,
    in any order of the grasps."""
    anchors = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    point = np.array([3, 3, 4, 4, 4, 5, 5])
    centres = np.array([[0.05, 0, 0], [0, 0.05, 0], [1.0, 0.05, 0], [1.0, 0, 0.05], [0.95, 0, 0],
                        [0, 0, 0.05], [0.05, 0, 0]])
    ok = np.array([False, True, True, False, True, False, False])
    order = np.arange(len(point)) if order == "failed first" else np.arange(len(point))[::-1]
    point, centres, ok = point[order], centres[order], ok[order]
    cand = proposal_labels(point, centres, ok, anchors, 0.1)
    assert dict(zip(cand["positive"].tolist(), cand["positive_ok"].tolist())) == {6: True, 9: True, 10: False}
    succ = proposal_labels(point, centres, ok, anchors, 0.1, label="success")
    assert succ["positive"].tolist() == [6, 9] and succ["positive_ok"].all()
    assert succ["negative"].tolist() == [7, 8, 10, 11]


def test_proposal_sample_is_one_quarter_successful_one_quarter_failed_half_negative():
    pts, batch = cylinder_view()
    model = GPNet(**dict(SMALL, max_proposals_train=400))
    t = model._targets(pts, batch)
    assert len(t["prop_label"]) == 400 and t["prop_label"].sum() == 200
    assert len(t["reg_contact"]) == 100          # the successful quarter is regressed


def test_sample_counts_split_half_positive_and_give_a_missing_kind_s_share_away():
    assert targets.sample_counts(4000, 10, 10, 10, 0.5) == (1000, 1000, 2000)     # GPNet's
    assert targets.sample_counts(8, 2, 4, 2, 0.25) == (1, 3, 4)
    assert targets.sample_counts(8, 2, 0, 5, 0.25) == (4, 0, 4)        # no failed positive
    assert targets.sample_counts(8, 0, 3, 5, 0.5) == (0, 4, 4)         # no successful one
    assert targets.sample_counts(8, 2, 4, 0, 0.5) == (4, 4, 0)         # no negative
    assert targets.sample_counts(8, 0, 0, 5, 0.5) == (0, 0, 8)         # no positive


def test_view_targets_of_a_tiny_view_by_hand():
    """Points p0, p1, p2 at z = 2 cm; a successful grasp p0-p1 (centre (0, 0, 2) cm) and a
    failed one from p2 (centre (0, 1, 2) cm).  The box holds 4 anchors, x = -+1.1,
    y = 1.1, z = 1.1 / 3.3 cm; within 19 mm of the successful centre: anchors 0 and 2 (the
    z = 1.1 cm ones), of the failed one: all four.  Keys are point * 4 + anchor."""
    p = np.array([[-0.03, 0, 0.02], [0.03, 0, 0.02], [0, 0.03, 0.02]])
    c1, c2 = p[[0, 2]], np.array([[0.03, 0, 0.02], [0, -0.01, 0.02]])
    centres, quats, widths = g.contacts_to_grasp(c1, c2, np.array([0.3, -0.5]))
    batch = {"gt_centers": centres, "gt_quats": quats, "gt_widths": widths,
             "gt_labels": np.array([1.0, 0.0])}
    cfg = dict(GPNet(**SMALL).config, positive_radius=0.019, outside_anchors=0,
               max_proposals_train=8, cls_grasps=4, cls_positive_fraction=0.5)
    t = targets.view_targets(p, batch, cfg, np.random.default_rng(0))
    np.testing.assert_allclose(t["anchors"], [[-0.011, 0.011, 0.011], [-0.011, 0.011, 0.033],
                                              [0.011, 0.011, 0.011], [0.011, 0.011, 0.033]],
                               atol=1e-7)
    # positives: keys 0, 2 (successful), 8..11 (failed); negatives: keys 1, 3.  Of 8: 2 + 2
    # positives, 4 negatives (both negative keys, then repeats)
    assert t["prop_label"].tolist() == [1] * 4 + [0] * 4
    keys = t["prop_contact"] * 4 + t["prop_anchor"]
    assert sorted(keys[:2]) == [0, 2] and set(keys[2:4]) <= {8, 9, 10, 11}
    assert len(set(keys[2:4])) == 2 and set(keys[4:]) == {1, 3}
    # regressed: the two successful proposals, towards the successful centre, one pitch each
    assert t["reg_contact"].tolist() == [0, 0] and t["reg_anchor"].tolist() == keys[:2].tolist()
    np.testing.assert_allclose(t["reg_offset"] * 0.019, centres[0] - t["anchors"][keys[:2]],
                               atol=1e-7)
    assert t["ang_row"].tolist() == [0, 1]
    np.testing.assert_allclose(t["ang_cos"], [0.3, 0.3], atol=1e-6)
    # classifier grasps: 2 successful (the one, twice) and 2 failed (the other, twice)
    assert t["cls_label"].tolist() == [1, 1, 0, 0]
    np.testing.assert_allclose(t["cls_c1"], p[[0, 0, 2, 2]], atol=1e-7)
    np.testing.assert_allclose(t["cls_cos"], [0.3, 0.3, -0.5, -0.5], atol=1e-6)
    # the batch's own classifier grasps replace the drawn ones
    own = {**batch, "cls_contacts": np.stack([c1, c2], 1), "cls_cos": np.array([0.1, 0.2]),
           "cls_labels": np.array([0.0, 1.0])}
    t2 = targets.view_targets(p, own, cfg, np.random.default_rng(0))
    assert t2["cls_label"].tolist() == [0, 1] and t2["cls_cos"].tolist() == [0.1, 0.2]
    np.testing.assert_allclose(t2["cls_centre"], (c1 + c2) / 2)


def test_each_regressed_row_gathers_every_pitch_of_its_key():
    """Rows ask for keys 3, 1, 2, 1 of the sorted keys 1, 1, 3 (cosines 0.1, 0.2, 0.3)."""
    row, cos = targets._gather_rows(np.array([1, 1, 3]), np.array([0.1, 0.2, 0.3]),
                                    np.array([3, 1, 2, 1]))
    assert row.tolist() == [0, 1, 1, 3, 3] and cos.tolist() == [0.3, 0.1, 0.2, 0.1, 0.2]


def test_view_targets_are_the_model_s_targets_and_follow_its_generator():
    """GPNet._targets is view_targets on the model's config and generator: the same
    generator state gives the same draws, another state other draws."""
    pts, batch = cylinder_view(n=200)
    model = GPNet(**SMALL, seed=4)
    state = model.get_rng_state()
    mine = model._targets(pts, batch)
    again = targets.view_targets(pts, batch, model.config, np.random.default_rng(4))
    assert mine.keys() == again.keys()
    assert all(np.array_equal(mine[k], again[k]) for k in mine)
    other = targets.view_targets(pts, batch, model.config, np.random.default_rng(5))
    assert not np.array_equal(mine["prop_contact"], other["prop_contact"])
    model.set_rng_state(state)
    assert np.array_equal(model._targets(pts, batch)["prop_anchor"], mine["prop_anchor"])


def test_multi_angle_loss_on_a_hand_computed_case():
    pred = torch.tensor([0.5, -0.2])
    row = torch.tensor([0, 0, 0, 1])
    target = torch.tensor([0.2, 0.6, 0.9, -0.2])
    # row 0: d = 0.09, 0.01, 0.16 (M = 3): (1 - 0.1 * 4/3) * 0.01 + 0.1/3 * 0.26
    # row 1: d = 0 (M = 1)
    want = ((1 - 0.1 * 4 / 3) * 0.01 + 0.1 / 3 * 0.26 + 0.0) / 2
    got = losses.angle_loss(pred, row, target, eps=0.1)
    assert got.item() == pytest.approx(want, rel=1e-6)
    assert got.item() != pytest.approx(((0.26 + 0.0) / 2), rel=1e-3)     # not a plain sum


def test_the_loss_terms_are_zero_or_least_for_a_perfect_prediction():
    labels = torch.tensor([1.0, 0.0, 1.0])
    right, wrong = 20 * (2 * labels - 1), -20 * (2 * labels - 1)
    for term in (losses.proposal_loss, losses.grasp_loss):
        loss, acc = term(right, labels)
        assert loss.item() < 1e-8 and acc.item() == 1.0
        bad, acc = term(wrong, labels)
        assert bad.item() > 19 and acc.item() == 0.0
    # a logit of exactly 0 reads negative for a proposal, positive for a grasp, as inference
    assert losses.proposal_loss(torch.zeros(2), torch.tensor([0.0, 1.0]))[1].item() == 0.5
    assert losses.grasp_loss(torch.zeros(2), torch.tensor([0.0, 1.0]))[1].item() == 0.5
    assert losses.proposal_loss(torch.zeros(1), torch.zeros(1))[1].item() == 1.0
    assert losses.grasp_loss(torch.zeros(1), torch.ones(1))[1].item() == 1.0
    off = torch.tensor([[0.1, -0.2, 0.3], [0.0, 0.5, -0.5]])
    assert losses.offset_loss(off, off).item() == 0.0
    # (0.1^2 + 0.2^2) summed over x, y, z, then averaged over the two rows
    moved = off + torch.tensor([[0.1, 0.2, 0.0], [0.0, 0.0, 0.0]])
    assert losses.offset_loss(moved, off).item() == pytest.approx(0.05 / 2, rel=1e-6)
    cos, row = torch.tensor([0.5, -0.2]), torch.tensor([0, 1])
    assert losses.angle_loss(cos, row, cos.clone(), eps=0.01).item() == 0.0
    assert losses.angle_loss(cos + 0.1, row, cos, eps=0.01).item() > 0
    assert losses.total_loss(*map(torch.tensor, (1.0, 2.0, 3.0, 4.0)), w_angle=0.5).item() == 8.5


def test_the_loss_uses_the_multi_angle_term_on_its_own_targets(monkeypatch):
    """GPNet.loss: angle = the multi-angle formula (by hand, per proposal) on the pitch sets
    of that step's targets, and total = proposal + grasp + w_angle * angle + offset."""
    torch.manual_seed(0)
    pts, batch = cylinder_view(n=200, n_grasps=150)
    # every contact pair at three successful pitches: pitch sets of three
    c1, c2, _ = g.grasp_to_contacts(batch["gt_centers"].numpy(), batch["gt_quats"].numpy(),
                                    batch["gt_widths"].numpy())
    cos = np.tile([-0.4, 0.0, 0.4], len(c1))
    centres, quats, widths = g.contacts_to_grasp(np.repeat(c1, 3, 0), np.repeat(c2, 3, 0), cos)
    batch.update(gt_centers=torch.tensor(centres, dtype=torch.float32),
                 gt_quats=torch.tensor(quats, dtype=torch.float32),
                 gt_widths=torch.tensor(widths, dtype=torch.float32), gt_labels=torch.ones(len(cos)))
    model = GPNet(**SMALL)
    seen = {}
    view_targets, regress = GPNet._targets, GPNet.regress
    monkeypatch.setattr(GPNet, "_targets", lambda self, *a: seen.setdefault("t", view_targets(self, *a)))
    monkeypatch.setattr(GPNet, "regress", lambda self, *a: seen.setdefault("r", regress(self, *a)))
    with torch.no_grad():
        out = model.loss(batch)
    t, cos = seen["t"], seen["r"][1].numpy().astype(np.float64)
    eps = model.config["angle_eps"]
    per_row = []
    for j in range(len(cos)):
        d = (cos[j] - t["ang_cos"][t["ang_row"] == j]) ** 2
        m = len(d)
        per_row.append((1 - eps * (m + 1) / m) * d.min() + eps / m * d.sum() if m else 0.0)
    assert len(cos) > 5 and np.bincount(t["ang_row"]).max() > 1       # some pitch sets of several
    assert float(out["angle"]) == pytest.approx(np.mean(per_row), rel=1e-5)
    want = (out["proposal"] + out["grasp"] + model.config["w_angle"] * out["angle"] + out["offset"])
    assert float(out["total"]) == pytest.approx(float(want), rel=1e-6)


# --------------------------------------------------------------------------- NMS
def nms_reference(centres, quats, scores, dist, angle):
    order = sorted(range(len(scores)), key=lambda i: -scores[i])     # stable
    kept = []
    for i in order:
        if all(not (np.linalg.norm(centres[i] - centres[j]) <= dist
                    and g.rotation_angle(quats[i], quats[j]) <= angle) for j in kept):
            kept.append(i)
    return kept


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nms_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = 150
    centres = rng.uniform(-0.05, 0.05, (n, 3))
    quats = rng.normal(size=(n, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    scores = rng.uniform(0.5, 1.0, n).round(2)                       # with ties
    ref = nms_reference(centres, quats, scores, 0.04, math.pi / 3)
    assert 1 < len(ref) < n
    assert grasp_nms(centres, quats, scores, 0.04, math.pi / 3, offset=0.0).tolist() == ref
    # by default on GPNet's protocol poses (midpoint + 15 mm along the gripper z)
    posed = centres + 0.015 * g.quat_to_matrix(quats)[:, :, 2]
    assert grasp_nms(centres, quats, scores, 0.04, math.pi / 3).tolist() == \
        nms_reference(posed, quats, scores, 0.04, math.pi / 3)
    # exact boundary: distance equal to the threshold suppresses
    c2 = np.array([[0.0, 0, 0], [0.04, 0, 0], [0.0400001, 0, 0]])
    q2 = np.tile([1.0, 0, 0, 0], (3, 1))
    assert grasp_nms(c2[:2], q2[:2], [1.0, 0.9]).tolist() == [0]
    assert grasp_nms(c2[[0, 2]], q2[:2], [1.0, 0.9]).tolist() == [0, 1]
    assert grasp_nms(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0)).shape == (0,)


def test_nms_suppresses_by_the_protocol_poses():
    """Midpoints 4.5 cm apart (kept), grippers tilted +-25 deg about y towards each other
    (50 deg apart, under pi/3): the poses 15 mm back are 4.5 - 3 sin 25 deg = 3.2 cm apart."""
    def about_y(deg):
        a = math.radians(deg) / 2
        return [math.cos(a), 0, math.sin(a), 0]

    centres = np.array([[0.0, 0, 0], [0.045, 0, 0]])
    towards, apart = np.array([about_y(25), about_y(-25)]), np.array([about_y(-25), about_y(25)])
    assert grasp_nms(centres, towards, [1.0, 0.9]).tolist() == [0]
    assert grasp_nms(centres, towards, [1.0, 0.9], offset=0.0).tolist() == [0, 1]
    assert grasp_nms(centres, apart, [1.0, 0.9]).tolist() == [0, 1]


# --------------------------------------------------------------------------- loss, predict
def test_loss_finite_and_decreasing():
    torch.manual_seed(0)
    pts, batch = cylinder_view(n=200)
    model = GPNet(**SMALL)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)

    def step(train):
        model._rng = np.random.default_rng(0)                       # the same targets
        out = model.loss(batch)
        if train:
            opt.zero_grad()
            out["total"].backward()
            opt.step()
        return {k: float(v.detach()) for k, v in out.items()}

    first = step(True)
    assert set(first) == {"total", "proposal", "grasp", "angle", "offset",
                          "proposal_accuracy", "grasp_accuracy"}
    assert all(math.isfinite(v) for v in first.values())
    assert first["offset"] > 0 and first["angle"] > 0
    for _ in range(5):
        step(True)
    last = step(False)
    assert all(math.isfinite(v) for v in last.values())
    assert last["total"] < first["total"]
    # the cls_* grasps of the batch feed the grasp classifier when present
    cls = {"cls_contacts": torch.tensor(np.stack(g.grasp_to_contacts(
        batch["gt_centers"].numpy(), batch["gt_quats"].numpy(),
        batch["gt_widths"].numpy())[:2], 1)[:30], dtype=torch.float32),
        "cls_cos": torch.zeros(30), "cls_labels": torch.ones(30)}
    with torch.no_grad():
        out = model.loss({**batch, **cls})
    assert math.isfinite(float(out["total"])) and float(out["grasp_accuracy"]) in (0.0, 1.0)


def test_predict_outputs_are_valid():
    torch.manual_seed(0)
    pts, _ = cylinder_view(n=250)
    model = GPNet(**SMALL)
    open_gates(model)
    out = model.predict(pts)
    n = len(out["scores"])
    assert out["n_proposals"] > 0 and out["n_before_nms"] >= n > 0
    assert out["centers"].shape == (n, 3) and out["quaternions"].shape == (n, 4)
    assert out["widths"].shape == (n,) and out["contacts"].shape == (n, 2, 3)
    assert np.allclose(np.linalg.norm(out["quaternions"], axis=1), 1, atol=1e-6)
    assert (out["widths"] < 0.085).all() and (out["centers"][:, 2] > 0).all()
    assert (out["scores"] >= 0.5).all() and (np.diff(out["scores"]) <= 0).all()
    # c1 is an observed point, the centre the midpoint, the width the contact distance
    d = np.linalg.norm(out["contacts"][:, 0, None] - pts[None], axis=-1).min(1)
    assert d.max() < 1e-6
    assert np.allclose(out["contacts"].mean(1), out["centers"], atol=1e-6)
    assert np.allclose(np.linalg.norm(out["contacts"][:, 1] - out["contacts"][:, 0], axis=1),
                       out["widths"], atol=1e-6)
    # NMS leaves no pair that it would suppress (at the protocol poses, as GPNet's test.py)
    posed = out["centers"] + 0.015 * g.quat_to_matrix(out["quaternions"])[:, :, 2]
    dist, ang = g.grasp_distance(posed, out["quaternions"], posed, out["quaternions"])
    clash = (dist <= 0.04) & (ang <= math.pi / 3)
    np.fill_diagonal(clash, False)
    assert not clash.any()
    assert len(model.predict(torch.tensor(pts), top_k=2)["scores"]) == min(2, n)
    # nms=False: every grasp that passed the gates, by score; NMS of those gives the default
    raw = model.predict(pts, nms=False)
    assert len(raw["scores"]) == out["n_before_nms"] > n and (np.diff(raw["scores"]) <= 0).all()
    kept = grasp_nms(raw["centers"], raw["quaternions"], raw["scores"])
    np.testing.assert_array_equal(raw["centers"][kept], out["centers"])
    # untrained, a closed gate gives an empty but well-formed answer
    with torch.no_grad():
        model.prop_head[-1][-1].bias.fill_(-20.0)
    empty = model.predict(pts)
    assert empty["centers"].shape == (0, 3) and empty["n_proposals"] == out["n_proposals"]
    with pytest.raises(ValueError):
        model.predict(np.zeros((5, 2)))


def test_slot_pool_is_the_weighted_sum_of_its_slots_by_table_or_by_gather():
    """relu(sum_k W_k (f[idx_k] + e) + b), the same whether the per-point table is used."""
    from l2g.models.gpnet.network import _SlotPool
    torch.manual_seed(0)
    pool = _SlotPool(k=3, c_in=4, c_out=5)
    feats, emb = torch.randn(6, 4), torch.randn(10, 4)
    idx = torch.randint(0, 6, (10, 3))
    by_hand = torch.relu(torch.einsum("pkc,kcd->pd", feats[idx] + emb[:, None], pool.weight)
                         + pool.bias)
    assert pool.use_table(6, 10) and not pool.use_table(6, 5)
    torch.testing.assert_close(pool(feats, idx, emb, table=pool.table(feats)), by_hand)
    torch.testing.assert_close(pool(feats, idx, emb, chunk=4), by_hand)
    assert (by_hand == 0).any() and (by_hand > 0).any()          # the ReLU acts


def test_the_network_and_inference_alone_predict_what_gpnet_predicts():
    """A bare GPNetNetwork with GPNet's weights, run by inference.predict_grasps, gives
    GPNet.predict's grasps exactly; the stages keep their gates (score, width, z)."""
    from l2g.models.encoders import build_encoder
    from l2g.models.gpnet.network import GPNetNetwork
    torch.manual_seed(0)
    pts, _ = cylinder_view(n=250)
    model = open_gates(GPNet(**SMALL))
    net = GPNetNetwork(build_encoder("pointnet"), dict(model.config))
    net.load_state_dict(model.state_dict())
    net.eval()
    want = model.predict(pts, nms=False)
    with torch.no_grad():
        got = inference.predict_grasps(net, pts.astype(np.float64), nms=False)
        top = inference.predict_grasps(net, pts.astype(np.float64), top_k=3)
    assert got.keys() == want.keys() and len(got["scores"]) > 0
    for k in want:
        assert np.array_equal(got[k], want[k]), k
    assert np.array_equal(top["centers"], model.predict(pts, top_k=3)["centers"])
    assert (got["widths"] < 0.085).all() and (got["centers"][:, 2] > 0).all()
    assert (got["scores"] >= 0.5).all()
    assert inference.predict_grasps(net, np.zeros((0, 3)))["n_proposals"] == 0


def test_predicted_centres_decode_the_offset_as_training_scales_it():
    """A constant offset v out of the regressor: every centre is an anchor + 0.038 m * v,
    the scale of the training targets (positive_radius)."""
    torch.manual_seed(0)
    pts, _ = cylinder_view(n=250)
    model = GPNet(**SMALL)
    v = torch.tensor([0.3, -0.2, 0.1])
    open_gates(model)
    with torch.no_grad():
        model.offset_head[-1].weight.zero_()
        model.offset_head[-1].bias.copy_(torch.atanh(v))
    raw = model.predict(pts, nms=False)
    anchors = make_anchors(torch.tensor(pts, dtype=torch.float32)).numpy()
    assert len(raw["centers"]) > 0
    implied = raw["centers"] - 0.038 * v.numpy()
    d = np.linalg.norm(implied[:, None] - anchors[None], axis=-1).min(axis=1)
    assert d.max() < 1e-5


def test_gpnet_neighbourhood_ranks_by_distance_inflated_along_the_anchor_direction():
    """Ranked by |p - c| (1 + |cos|) with the contact-to-anchor direction: a point 3.5 mm
    along it (7 mm) ranks after one 4 mm across it (4 mm); one 12 mm away is beyond the
    11 mm radius and its slot repeats the best point, the contact itself."""
    from l2g.models.gpnet.network import _neighbourhood
    points = torch.tensor([[0.0, 0, 0], [0.0035, 0, 0], [0, 0.004, 0], [0, 0.012, 0]])
    contacts, toward = points[:1], torch.tensor([[0.05, 0, 0]])
    candidates = torch.tensor([[0, 1, 2, 3]])
    idx = _neighbourhood(points, contacts, toward, candidates, k=4, radius=0.011)
    assert idx.tolist() == [[0, 2, 1, 0]]
    assert _neighbourhood(points, contacts, toward, candidates, k=6, radius=0.011).tolist() == [[0, 2, 1, 0, 0, 0]]


# --------------------------------------------------------------------------- checkpoints
def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    pts, _ = cylinder_view(n=200)
    model = GPNet(**SMALL, nms_dist=0.03)
    open_gates(model)
    path = save_checkpoint(model, tmp_path / "sub" / "gpnet.pt", extra={"epoch": 3})
    loaded, extra = load_checkpoint(path)
    assert extra == {"epoch": 3} and loaded.config == model.config
    for (k, v), (k2, v2) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    a, b = model.predict(pts), loaded.predict(pts)
    assert np.array_equal(a["centers"], b["centers"]) and np.array_equal(a["scores"], b["scores"])
    assert [p.name for p in path.parent.iterdir()] == ["gpnet.pt"]        # no temp file left

    with pytest.raises(ValueError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")
    torch.save({"kind": "l2g", "config": {}, "state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="l2g"):
        load_checkpoint(tmp_path / "other.pt")
    bad = torch.load(path, weights_only=True)
    bad["config"]["local_k"] = 8                                          # other weight shapes
    torch.save(bad, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="weights do not match"):
        load_checkpoint(tmp_path / "bad.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(ValueError):
        GPNet(**SMALL, gate=-1.0)
    with pytest.raises(TypeError):
        GPNet(**SMALL, no_such_option=1)


def test_denser_annotation_only_turns_negatives_into_positives(load_script):
    """benchmarks/proposal_labels.py: the same annotation twice finds no hidden positive; the
    first half of the grasps against all of them finds some, and keeps every positive."""
    from types import SimpleNamespace
    script = load_script("benchmarks/proposal_labels.py")
    pts, batch = cylinder_view(n_grasps=800)
    full = {"centers": batch["gt_centers"].numpy().astype(np.float64),
            "quats": batch["gt_quats"].numpy().astype(np.float64),
            "widths": batch["gt_widths"].numpy().astype(np.float64),
            "success": batch["gt_labels"].numpy() > 0.5}
    half = {k: v[:400] for k, v in full.items()}
    cfg = SimpleNamespace(grid_size=10, grid_pitch=0.022, positive_radius=0.038)
    same = script.compare_view(pts, half, half, cfg)
    assert same["negatives"] > 0 and same["negatives_dense_positive"] == 0
    assert same["dense_positives_labelled_positive"] == same["dense_positives_on_contacts"] == same["positives"]
    denser = script.compare_view(pts, half, full, cfg)
    assert 0 < denser["negatives_dense_successful"] <= denser["negatives_dense_positive"] < denser["negatives"]
    assert denser["dense_positives_labelled_positive"] == denser["positives"]
    assert denser["dense_positives_on_contacts"] > denser["positives"]
