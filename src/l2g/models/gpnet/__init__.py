"""GPNet baseline (Wu et al., *Grasp Proposal Networks*, NeurIPS 2020); see :mod:`.model`."""
from l2g.models.gpnet.model import (CHECKPOINT_KIND, NORMALIZER, GPNet, _neighbourhood, grasp_nms,
                                    load_checkpoint, make_anchors, make_proposals,
                                    proposal_labels, save_checkpoint)

__all__ = ["GPNet", "grasp_nms", "make_anchors", "make_proposals", "proposal_labels",
           "save_checkpoint", "load_checkpoint"]
