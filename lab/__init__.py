"""ninebyte lab: what runs the system rather than being it.

Nothing in `protocol`, `analyzer` or `synthesizer` imports this package; it imports them.

* `demo` (``python -m lab.demo``, ``make demo``): the whole system on a clip, with pictures.
* `evaluation` (``python -m lab.evaluation``, ``make experiments``): the paper's Section VII
  regenerated on real data, with the MPEG-4 FAP coders it compares against.
* `evaluate_pose` (``python -m lab.evaluate_pose``): the analyzer's head pose against ground truth.
* `bench` (``python -m lab.bench.analyzer|synthesizer|model``, ``make bench``): speed figures.
* `model`: the expression model's learning toolkit (expert prior, learning, evaluation, build);
  `protocol.model` keeps what both ends need at run time.
* `assets` (``python -m lab.assets fetch``): the pinned files fetched at set-up;
  `shared_data`: where the shared real data is.
"""
