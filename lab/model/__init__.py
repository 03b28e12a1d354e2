"""The expression model's learning toolkit: everything that makes `protocol/model/expression_model.*`.

* `prior` - the expert numbers (Tables III, V, VI) and `expert_model()`; `calibrate` - neutral
  calibration of the onsets;
* `data` - the analyzer's FAP CSV and label TSV; `learn` (``python -m lab.model.learn``) -
  cut points and EM for the CPTs;
* `evaluate` (``python -m lab.model.evaluate``) - leave-one-performer-out accuracy, evidence weight;
* `build` (``python -m lab.model.build``) - regenerate the committed files; `tables`
  (``python -m lab.model.tables``) - Table VI; `sampling` - synthetic data from a model.

See README.md here for the decisions and the figures.
"""
