"""ninebyte analyzer: video in, 9-byte frames out (paper Sec. IV, Fig. 3).

A pipeline of small stages, one module each:

* `sources`: camera (V4L2), video file, image, folder of images; `capture`: the decode-ahead
  thread for files, newest-frame capture for live sources.
* `tracker`: MediaPipe FaceLandmarker (478 landmarks, iris included).
* (`protocol.canonical_face`: the tracker's generic 3D face, read from the .task bundle.)
* `pose`: weak-perspective pose and pose removal (Eqs. 2-5); `fapu` / `neutral`: the neutral
  face and its FAPUs (Table II), `running_neutral`: the calm face learned as the session goes;
  `faps`: the Table III measures in FAPU, missing when unreliable; `residual`: gaze from the
  irises and the residual layer's bytes.
* `pipeline`: `analyze_frames`, `analyze_stills` (iterators of `FrameResult`); `daemon`:
  `Analyzer` (the daemon loop); the wire: `client` (TCP) and `publisher` (through a NATS broker,
  its connection in `broker_connection`); `outputs`: sinks (CSV, recording), statistics.
* `cli` (``python -m analyzer``), its typed one-line errors in `errors`.

Its bench (``python -m lab.bench.analyzer``) and pose evaluation (``python -m lab.evaluate_pose``)
are in `lab`; this package never imports `synthesizer` or `lab`.
"""
