"""One frame's way from the wire to pixels: P(Theta) + pose -> FAPs -> mesh -> image.

The six steps at the end of the paper's Section VI, steps 4-6 here:

4. P(X = true | e) by the synthesis BN, 5. the amplitudes by Eq. 11
   (`protocol.model.FapSynthesizer`); a frame with the residual layer then sets the jaw,
   the upper lids and the gaze, and corrects the other FAPs (`protocol.model.residual`);
6. the FAP animation tables deform the frontal face (`deformation.FaceRig`, one sparse
   product), then the head turns by the received yaw/pitch/roll
   (`protocol.pose_convention.rotation_matrix`, eyes and mouth with it), then the
   renderer draws it.

`FaceAnimator` is the CPU part (no GL, safe to share between threads: read-only
arrays).  `FrameRenderer` adds a `Renderer`, so it belongs to the one thread that
made it.  The live server and ``replay`` both draw through `FrameRenderer.pose_frame`, `draw`
and `finish` (`render_frame` is the three at once): one code path for every output.  Its
`RenderedFrame` carries the image and the FAPs and amplitudes it was drawn with forward to
the sinks, which never recompute them.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from protocol.model.residual import apply_residual
from protocol.pose_convention import rotation_matrix

from . import defaults
from .default_model import default_synthesizer
from .deformation import FaceRig, rotate_head
from .face_model import FaceModel, default_face_model
from .interpretation import FapInterpreter
from .level_pose import LevelPoser
from .renderer import NormalEstimator, Renderer
from .stage_timer import StageTimer


@functools.lru_cache(maxsize=1)
def default_rig() -> FaceRig:
    return FaceRig(default_face_model())


@functools.lru_cache(maxsize=1)
def default_interpreter() -> FapInterpreter:
    return FapInterpreter(default_rig())


@dataclass(frozen=True)
class RenderedFrame:
    """One frame drawn: what every sink is handed (computed once, passed forward)."""

    image: np.ndarray  # (h, w, 3) uint8, top row first, in the renderer's channel order
    fap_values: Mapping[int, float]  # signed MPEG-4 FAP values (FAPU) the face was posed with
    amplitudes: Mapping[str, float]  # Eq. 11 amplitude of every FAP measure, by MEASURES key


@dataclass(frozen=True)
class PosedFrame:
    """A frame's CPU half, ready to draw: the mesh posed for it and what its sinks get besides the image."""

    vertices: np.ndarray  # (n, 3) float32, the drawn level's vertices
    normals: np.ndarray  # (n, 3) float32
    fap_values: Mapping[int, float]
    amplitudes: Mapping[str, float]


class FaceAnimator:
    """P(Theta) and pose to a posed, shaded-ready mesh.  No GL."""

    def __init__(self, face: FaceModel | None = None, synthesizer=None):
        self.face = face or default_face_model()
        self.rig = default_rig() if face is None else FaceRig(self.face)
        self.interpret = default_interpreter() if face is None else FapInterpreter(self.rig)
        self.synthesizer = synthesizer or default_synthesizer()
        self.normals = NormalEstimator(self.face.faces, self.face.n_vertices)
        self._centre = self.face.head_centre.astype(np.float32)

    def fap_values(self, probabilities: Sequence[float]) -> dict[int, float]:
        """Steps 4-5: signed FAP values (FAPU) by FAP number, incl. the inferred cheeks 41/42."""
        return self.synthesizer.fap_values(np.asarray(probabilities, dtype=np.float64))

    def frame_fap_values(self, frame) -> dict[int, float]:
        """Steps 4-5 for one received `protocol.frame.Frame`: the expression model's FAPs, with the
        residual layer's jaw, lids, gaze and components laid over them when the frame has one."""
        faps = self.fap_values(frame.probabilities)
        if frame.residual is not None:
            faps = apply_residual(faps, frame.residual, self.synthesizer.model.residual)
        return faps

    def amplitudes(self, probabilities: Sequence[float]) -> dict[str, float]:
        """Step 5: the Eq. 11 amplitude (FAPU, >= 0) of every FAP measure."""
        return self.synthesizer.amplitudes(np.asarray(probabilities, dtype=np.float64))

    def pose(self, fap_values: Mapping[int, float], yaw: float, pitch: float, roll: float) -> tuple[np.ndarray, np.ndarray]:
        """Step 6: deform the frontal face (FAP values read as the analyzer measures them,
        `interpretation`), then turn the head; (vertices, normals), each (n, 3)."""
        posed = self.turn(self.rig.deform(self.interpret(fap_values)), yaw, pitch, roll)
        return posed, self.normals(posed)

    def turn(self, frontal: np.ndarray, yaw: float, pitch: float, roll: float) -> np.ndarray:
        """Frontal vertices (any subset of the mesh's) turned about the head centre: (k, 3) float32."""
        rotation = np.asarray(rotation_matrix(yaw, pitch, roll), dtype=np.float32)
        return rotate_head(frontal.astype(np.float32), rotation, self._centre)  # float32 from here: half the work


class FrameRenderer:
    """Draws the avatar for one frame: ``render(probabilities, yaw, pitch, roll) -> (h, w, 3) uint8``.

    Builds its own GL context: make and use it in one thread.  ``channel_order="bgr"``
    gives OpenCV's order (what the video and JPEG sinks want) at no cost.
    """

    def __init__(self, width: int = defaults.WIDTH, height: int = defaults.HEIGHT, *, channel_order: str = "rgb",
                 antialias: str = defaults.ANTIALIAS, animator: FaceAnimator | None = None, timer: StageTimer | None = None):
        self.animator = animator or FaceAnimator()
        face = self.animator.face
        faces, colors = face.detail_for(height)
        self.pose = LevelPoser(self.animator, faces)  # what this level draws, not the whole mesh
        self.renderer = Renderer(self.pose.faces, np.asarray(colors)[self.pose.drawn], len(self.pose.drawn),
                                 width, height, antialias=antialias, channel_order=channel_order)
        self.timer = timer or StageTimer()
        self.width, self.height = width, height
        self._drawing_s = 0.0  # the frame in flight's time in `draw`, counted with its `finish`

    def render_faps(self, fap_values: Mapping[int, float], yaw: float = 0.0, pitch: float = 0.0,
                    roll: float = 0.0) -> np.ndarray:
        """FAP values and a head pose -> the image, drawn at once (the same steps as a received frame's)."""
        posed = PosedFrame(*self._posed_mesh(fap_values, yaw, pitch, roll), fap_values, {})
        self.draw(posed)
        return self.finish(posed).image

    def render(self, probabilities: Sequence[float], yaw: float = 0.0, pitch: float = 0.0,
               roll: float = 0.0) -> np.ndarray:
        t0 = time.perf_counter()
        faps = self.animator.fap_values(probabilities)
        self.timer.add("bn", time.perf_counter() - t0)
        return self.render_faps(faps, yaw, pitch, roll)

    def render_frame(self, frame) -> RenderedFrame:
        """A `protocol.frame.Frame` -> its image with the FAPs and amplitudes it was drawn with."""
        posed = self.pose_frame(frame)
        self.draw(posed)
        return self.finish(posed)

    def pose_frame(self, frame) -> PosedFrame:
        """A `protocol.frame.Frame`'s CPU half: its FAPs and amplitudes (steps 4-5), the posed mesh (step 6)."""
        t0 = time.perf_counter()
        faps = self.animator.frame_fap_values(frame)
        amplitudes = self.animator.amplitudes(frame.probabilities)
        self.timer.add("bn", time.perf_counter() - t0)
        return PosedFrame(*self._posed_mesh(faps, frame.yaw, frame.pitch, frame.roll), faps, amplitudes)

    def _posed_mesh(self, fap_values: Mapping[int, float], yaw: float, pitch: float,
                    roll: float) -> tuple[np.ndarray, np.ndarray]:
        """The drawn level's vertices and normals posed for these FAPs and angles (the "deform" stage)."""
        t0 = time.perf_counter()
        mesh = self.pose(fap_values, yaw, pitch, roll)
        self.timer.add("deform", time.perf_counter() - t0)
        return mesh

    def draw(self, posed: PosedFrame) -> None:
        """Start drawing ``posed`` and return: the rasterizer draws it while the caller poses the next."""
        t0 = time.perf_counter()
        self.renderer.draw(posed.vertices, posed.normals)
        self._drawing_s = time.perf_counter() - t0

    def finish(self, posed: PosedFrame) -> RenderedFrame:
        """The frame `draw` started, read back (the "render" stage: this thread's time in both)."""
        t0 = time.perf_counter()
        image = self.renderer.finish()
        self.timer.add("render", self._drawing_s + time.perf_counter() - t0)
        return RenderedFrame(image, posed.fap_values, posed.amplitudes)

    def close(self) -> None:
        self.renderer.release()
