"""The coupled expression model (Sections V-VI): one static BN file shared by both ends.

* `ExpressionModel` / `load_default_model()` - structure + CPTs (BIF) + thresholds, f_max,
  transition (JSON); ``model.fingerprint`` (32 bytes) identifies it in the session header.
* `ExpressionFilter` - the analysis end's DBN filter (Eqs. 6-7): FAPs -> P(Theta).
* `FapSynthesizer` - the synthesis end (Eqs. 8-11): P(Theta) -> P(FAP true) -> amplitudes.

See structure.py for the graph and its wiring decisions, compiled.py for the exact inference;
the expert numbers and the learning that made the files are in `lab.model` (lab/model/README.md).
"""

from protocol.model.dbn import ExpressionFilter
from protocol.model.model import ExpressionModel, ModelError, load_default_model
from protocol.model.synthesis import FapSynthesizer

__all__ = ["ExpressionFilter", "ExpressionModel", "FapSynthesizer", "ModelError", "load_default_model"]
