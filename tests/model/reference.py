"""pyAgrum as the independent reference: exact inference on the same BIF file."""

from __future__ import annotations

import numpy as np
import pyagrum as gum

from protocol.model.structure import FAP_NODES, LEVELS, THETA


def load_bn(model, tmp_path):
    path = tmp_path / "m.bif"
    path.write_text(model.bif_text())
    return gum.loadBN(str(path))


def posterior_theta(bn, prior, levels, nodes=FAP_NODES) -> np.ndarray:
    """P(Theta | levels observed on `nodes`: the own FAP nodes, or the generic ones)."""
    bn.cpt(THETA).fillWith([float(p) for p in prior])
    ie = gum.LazyPropagation(bn)
    ie.setEvidence({nodes[j]: LEVELS[int(lv)] for j, lv in enumerate(levels) if lv >= 0})
    ie.makeInference()
    return ie.posterior(THETA).toarray()


def fap_marginals(bn, prior) -> np.ndarray:
    """(n_fap, 3) P(FAP_j = level) with Theta's prior set to ``prior`` (soft evidence on Theta)."""
    bn.cpt(THETA).fillWith([float(p) for p in prior])
    ie = gum.LazyPropagation(bn)
    ie.makeInference()
    return np.array([ie.posterior(n).toarray() for n in FAP_NODES])
