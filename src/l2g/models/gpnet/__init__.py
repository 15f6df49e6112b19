"""GPNet baseline (Wu et al., *Grasp Proposal Networks*, NeurIPS 2020).

The pipeline follows the published method; every place where it departs from it is said
so in the module of that part ("deviation").  The parts, each usable on its own:

- :mod:`.proposals`: grid anchors, (contact, anchor) proposals and their labels;
- :mod:`.targets`: the training targets of one view (sampled proposals, regression
  targets, classifier grasps), drawn from a given generator;
- :mod:`.network`: the encoder, neighbourhoods, slot pools and heads
  (:class:`~.network.GPNetNetwork`);
- :mod:`.losses`: the loss terms;
- :mod:`.inference`: the test-time pipeline of one cloud and :func:`grasp_nms`;
- :mod:`.model`: :class:`GPNet`, which joins them (``.loss(batch)``, ``.predict(points)``),
  and its checkpoints.
"""
from l2g.data.views import NORMALIZER
from l2g.models.gpnet.inference import grasp_nms
from l2g.models.gpnet.model import CHECKPOINT_KIND, GPNet, load_checkpoint, save_checkpoint
from l2g.models.gpnet.proposals import make_anchors, make_proposals, proposal_labels

__all__ = ["GPNet", "grasp_nms", "make_anchors", "make_proposals", "proposal_labels",
           "save_checkpoint", "load_checkpoint"]
