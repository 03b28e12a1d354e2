"""ninebyte synthesizer: 9-byte frames in, a rendered 3D face out (the paper's Section VI).

Layers, each testable alone:

* `face_model` - the generic face built from the tracker's canonical mesh (`protocol.canonical_face`) (skin, lips, brows, eyes, mouth cavity, FAPUs);
* `deformation` - the FAP animation tables as one sparse matrix (vertices = neutral + B @ f);
* `renderer` - moderngl over EGL, one context per thread, FXAA;
* `pipeline` - P(Theta) + pose -> FAPs (`protocol.model`) -> mesh -> image (`FrameRenderer`);
* `sinks` - MP4, PNG, FAP CSV, live preview;
* `session` / `server` / `preview` - the asyncio TCP server, a render process per session;
* `replay`, `pictures`, ``__main__`` - ``python -m synthesizer serve|replay|inspect``
  (its bench: ``python -m lab.bench.synthesizer``).

Library entry points: ``synthesizer.pipeline.FrameRenderer(width, height).render(p, yaw, pitch,
roll)`` -> (h, w, 3) uint8 RGB; ``synthesizer.server.SynthesizerServer`` / ``run_in_thread``;
``synthesizer.replay.render_recording``.
"""
