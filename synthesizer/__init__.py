"""ninebyte synthesizer: 9-byte frames in, a rendered 3D face out (the paper's Section VI).

Layers, each testable alone:

* the face: `face_model` - the generic face built from the tracker's canonical mesh
  (`protocol.canonical_face`): skin, lips, brows, eyes, mouth cavity, FAPUs (built by `face_build`
  with `mesh_ops`, the array operations; kept built on disk by `face_cache`); `deformation` - the
  FAP animation tables as one sparse matrix (vertices = neutral + B @ f), their per-FAP settings in
  `fap_rules`; `interpretation` - FAP values as the analyzer measures them -> the tables' amplitudes;
* a frame: `pipeline` - P(Theta) + pose -> FAPs (`protocol.model`) -> mesh -> image (`FaceAnimator`,
  `FrameRenderer`); `renderer` - moderngl over EGL, one context per thread, FXAA;
* the server: `server` (the asyncio TCP server), `session` (one live session), its states
  (`session_state`), its header judged (`handshake`), stalls (`stall`), what it reports (`results`);
  `render_pool` / `worker` / `engine` / `session_rendering` - a fixed pool of render workers, each one
  GL context serving many sessions; `access` - who may connect (token, TLS); `defaults`;
* outputs: `sinks` - MP4, PNG, FAP CSV, ARKit CSV (`arkit`), VMC (`vmc`); `preview` - the MJPEG page;
  `web` - the browser viewer (the page rebuilds the face itself from `gltf_export`'s avatar), fed by
  `events` (the sessions' opened / frame / closed seam); `broker` - sessions through NATS;
* ``__main__`` - ``python -m synthesizer serve|replay|inspect|export-gltf`` (`replay`, `pictures`;
  the bench: ``python -m lab.bench.synthesizer``).

Library entry points: ``synthesizer.pipeline.FrameRenderer(width, height).render(p, yaw, pitch,
roll)`` -> (h, w, 3) uint8 RGB; ``synthesizer.server.SynthesizerServer`` / ``run_in_thread``;
``synthesizer.replay.render_recording``.
"""
