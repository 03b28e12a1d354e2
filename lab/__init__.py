"""ninebyte lab: what runs the system rather than being it.

Nothing in `protocol`, `analyzer` or `synthesizer` imports this package; it imports them.

* `demo` (``python -m lab.demo``, ``make demo``): the whole system on a clip, with pictures.
* `evaluation` (``python -m lab.evaluation``, ``make experiments``): the paper's Section VII
  regenerated on real data, with the MPEG-4 FAP coders it compares against.
* `evaluate_pose` (``python -m lab.evaluate_pose``): the analyzer's head pose against ground truth.
* `bench` (``python -m lab.bench.analyzer|landmarker|synthesizer|model|web_viewers|broker``,
  ``make bench``): speed figures; `browser`: how the benches and the tests start chromium.
* `model`: the expression model's learning toolkit (expert prior, learning, evaluation, build);
  `protocol.model` keeps what both ends need at run time.
* `assets` (``python -m lab.assets fetch``): the pinned files fetched at set-up;
  `shared_data`: where the shared real data is; `palette`: one colour per expression in its pictures;
  `compare_csv` (``python -m lab.compare_csv A.csv B.csv``): do two analyzer CSVs measure the same.
"""
