"""Where rendered frames go: a (fragmented, H.264) MP4 file, PNG files, the FAP CSV, the ARKit CSV,
the live preview.

Every sink has ``write(index, frame, rendered)`` (the received `protocol.frame.Frame` and
the `pipeline.RenderedFrame` drawn from it) and ``close()`` (idempotent;
closing is what makes an MP4 playable, so sessions close in ``finally``).  Images are
BGR (OpenCV's order; the session renders in that order directly).  Sinks run in the
session's render worker.  The preview is different: `preview_hub.PreviewHub` keeps only the
newest image of each live session for the preview page (it never queues: a slow viewer skips
frames, the video never does).
"""

from __future__ import annotations

import functools
import logging
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from protocol.facs import MEASURES
from protocol.row_files import RowFile
from protocol.vocabulary import EXPRESSIONS

from .deformation import ANIMATED_FAPS
from .session_outputs import SinkError

log = logging.getLogger(__name__)


class Mp4Sink:
    """Fragmented MP4 through PyAV (FFmpeg): H.264 (libx264) where FFmpeg has it, else MPEG-4 part 2.

    Every frame is its own fragment, flushed to the OS as it is written: a video cut short by
    a killed process, a full disk or a power cut still plays up to about its last frame (the
    muxer writes a frame's fragment when the next frame arrives; an ordinary MP4 is unreadable
    until its index is written at the end).  The encoder has
    no look-ahead and one thread, so a frame's packet leaves with the frame, and the same
    frames always give the same bytes (a replay is the live video exactly).

    x264's "ultrafast" at CRF 22 has about half the instructions per frame of "superfast" at
    CRF 20 with the same quality on rendered faces (PSNR 40.1 vs 40.2 dB at 640x480, 36.1 dB
    both at 160x120) for a stream about a fifth larger (1.3 vs 1.1 Mbit/s at 640x480, 30 fps).
    """

    CONTAINER_OPTIONS = {"movflags": "empty_moov+default_base_moof+frag_every_frame", "flush_packets": "1"}
    H264_OPTIONS = {"preset": "ultrafast", "tune": "zerolatency", "crf": "22"}

    def __init__(self, path: Path | str, fps: float, size: tuple[int, int]):
        import av  # PyAV: FFmpeg's encoders and muxers

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.size = size
        if size[0] % 2 or size[1] % 2:
            raise SinkError(f"{self.path}: a video's width and height must be even, not {size[0]}x{size[1]}")
        try:
            self._container = av.open(str(self.path), "w", format="mp4", options=self.CONTAINER_OPTIONS)
        except OSError as exc:
            raise SinkError(f"cannot open {self.path} for writing: {exc.strerror or exc}") from None
        self._stream = self._add_stream(self._container, Fraction(round(fps * 100), 100), size)
        self._av = av
        self.frames = 0

    @classmethod
    def _add_stream(cls, container, rate: Fraction, size: tuple[int, int]):
        codec = video_codec()
        stream = container.add_stream(codec, rate=rate)
        stream.width, stream.height = size
        stream.pix_fmt = "yuv420p"
        stream.codec_context.thread_count = 1
        if codec == "libx264":
            stream.options = dict(cls.H264_OPTIONS)
        else:
            stream.codec_context.gop_size = max(1, int(rate))
            stream.bit_rate = 4_000_000
        return stream

    def write(self, index: int, frame, rendered) -> None:
        picture = self._av.VideoFrame.from_numpy_buffer(rendered.image, format="bgr24")  # no copy
        picture.pts = self.frames
        try:
            self._container.mux(self._stream.encode(picture))
        except OSError as exc:  # a full disk, a vanished folder
            raise SinkError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self.frames += 1

    def close(self) -> None:
        if self._container is None:
            return
        container, self._container = self._container, None
        try:
            container.mux(self._stream.encode(None))  # nothing is held back; flushes the encoder
        finally:
            container.close()


@functools.lru_cache(maxsize=1)
def video_codec() -> str:
    """libx264 (what browsers play) if this FFmpeg build has it, else MPEG-4 part 2."""
    import av
    try:
        av.codec.Codec("libx264", "w")
        return "libx264"
    except Exception:  # av.codec.codec.UnknownCodecError: an FFmpeg build without x264
        return "mpeg4"


def warm_up_video() -> None:
    """Load FFmpeg and open the video encoder once (about 0.1 s the first time in a process), so
    that a render worker's first session does not hold up the sessions it shares the worker with."""
    import av
    from fractions import Fraction

    context = av.CodecContext.create(video_codec(), "w")
    context.width, context.height, context.pix_fmt = 16, 16, "yuv420p"
    context.time_base = Fraction(1, 30)
    if video_codec() == "libx264":
        context.options = dict(Mp4Sink.H264_OPTIONS)
    picture = av.VideoFrame(16, 16, "yuv420p")
    picture.pts = 0
    context.encode(picture)
    context.encode(None)


class PngSink:
    """One PNG per frame: DIR/frame_000000.png (the received frame index)."""

    def __init__(self, directory: Path | str, prefix: str = "frame"):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.prefix = prefix

    def write(self, index: int, frame, rendered) -> None:
        path = self.directory / f"{self.prefix}_{index:06d}.png"
        if not cv2.imwrite(str(path), rendered.image):
            raise SinkError(f"cannot write {path}")

    def close(self) -> None:
        pass


FAP_COLUMNS = tuple(f"fap_{n}" for n in ANIMATED_FAPS)
AMPLITUDE_COLUMNS = tuple(f"amp_{k}" for k in MEASURES)
CSV_COLUMNS = ("frame", *(f"p_{e}" for e in EXPRESSIONS), "yaw", "pitch", "roll", *FAP_COLUMNS, *AMPLITUDE_COLUMNS)


class FapCsvSink:
    """DIR/<session>.faps.csv: per frame its index, the six received probabilities, the pose,
    every signed FAP value the face was posed with (FAPU, columns fap_3 ... fap_62; the eyeball
FAPs 23-26 in AU, 0 unless the residual layer sets them) and the Eq. 11
    amplitude of every measure (amp_3, amp_5_, ...), as the pipeline computed them."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rows = RowFile(self.path, CSV_COLUMNS)
        self.rows = 0

    def write(self, index: int, frame, rendered) -> None:
        faps, amps = rendered.fap_values, rendered.amplitudes
        row = [index, *(f"{p:.6f}" for p in frame.probabilities), f"{frame.yaw:.3f}", f"{frame.pitch:.3f}",
               f"{frame.roll:.3f}", *(f"{faps.get(n, 0.0):.3f}" for n in ANIMATED_FAPS),
               *(f"{amps.get(k, 0.0):.3f}" for k in MEASURES)]
        self._rows.write(row)  # to the OS per row: a crash of this process loses no row
        self.rows += 1

    def close(self) -> None:
        self._rows.close()


def open_sinks(mp4: Path | str, fps: float, size: tuple[int, int], *, csv_path: Path | str | None = None,
               frames_dir: Path | str | None = None, arkit_path: Path | str | None = None,
               vmc: tuple[str, int] | None = None, synthesizer=None) -> list:
    """The sinks of one rendering (live session or replay): the MP4, and when asked the FAP CSV,
    the PNG frames, the ARKit CSV and a VMC sender to (host, port) (the last two take their
    scales from ``synthesizer``'s expression model).  A folder or file that cannot be made is a
    `SinkError` (an output, not an input, failed); whatever was already opened is closed first."""
    sinks: list = []
    try:
        sinks.append(Mp4Sink(mp4, fps, size))
        if csv_path is not None:
            sinks.append(FapCsvSink(csv_path))
        if frames_dir is not None:
            sinks.append(PngSink(frames_dir))
        if arkit_path is not None or vmc is not None:
            from .arkit import ArkitCsvSink, ArkitMapping
            mapping = ArkitMapping(synthesizer)
            if arkit_path is not None:
                sinks.append(ArkitCsvSink(arkit_path, fps, mapping))
            if vmc is not None:
                from .vmc import VmcSink
                sinks.append(VmcSink(*vmc, mapping))
    except BaseException as exc:
        close_sinks(sinks)
        if isinstance(exc, OSError):
            raise SinkError(f"cannot create {exc.filename or mp4}: {exc.strerror or exc}") from None
        raise
    return sinks


def close_sinks(sinks: list, owner: str = "") -> None:
    """Close every sink, even when one fails (logged, naming ``owner``): each video must still be finished."""
    for sink in sinks:
        try:
            sink.close()
        except Exception:
            log.exception("%s: closing %s failed", owner, type(sink).__name__)
