"""ninebyte analyzer: video in, 9-byte frames out (paper Sec. IV, Fig. 3).

A pipeline of small stages, one module each:

* `sources`: camera (V4L2), video file, image, folder of images; `capture`: the decode-ahead
  thread for files, newest-frame capture for live sources.
* `tracker`: MediaPipe FaceLandmarker (478 landmarks, blendshapes, head matrix).
* (`protocol.canonical_face`: the tracker's generic 3D face, read from the .task bundle.)
* `pose`: weak-perspective pose and pose removal (Eqs. 2-5); `fapu` / `neutral`: the neutral
  face and its FAPUs (Table II); `faps`: the Table III measures in FAPU, missing when unreliable.
* `pipeline`: `analyze_frames`, `analyze_stills` (iterators of `FrameResult`); `daemon`:
  `Analyzer` (the daemon loop); `client`: the TCP client; `outputs`: sinks (CSV, recording), statistics.
* `cli` (``python -m analyzer``).

Its bench (``python -m lab.bench.analyzer``) and pose evaluation (``python -m lab.evaluate_pose``)
are in `lab`; this package never imports `synthesizer` or `lab`.
"""
