"""The H.264 MP4 encoder (PyAV, whose wheels bring FFmpeg with libx264), at an exact rational frame
rate."""


from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import numpy as np

from blf_mujoco.video.gl import VideoUnavailable, _one_line


# ------------------------------------------------------------------------------- encoder
class Mp4Writer:
    """H.264 (libx264, yuv420p) in MP4 through PyAV, at an exact rational frame rate."""

    def __init__(self, path: Path, width: int, height: int, rate: Fraction, crf: int = 20,
                 preset: str = "veryfast"):
        try:
            import av
        except ImportError as exc:
            raise VideoUnavailable(f"the MP4 encoder needs PyAV (pip install av): {_one_line(exc)}") from None
        codec = None
        for name in ("libx264", "h264"):
            try:
                av.codec.Codec(name, "w")
            except Exception:  # noqa: BLE001 - an unknown codec raises an FFmpeg error
                continue
            codec = name
            break
        if codec is None:
            raise VideoUnavailable(f"this PyAV build (av {av.__version__}) has no H.264 encoder")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # Written beside its place and renamed over it when finished: whole or absent.
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp-{os.getpid()}-{id(self):x}.mp4")
        try:
            self._container = av.open(str(self._tmp), mode="w", format="mp4")
        except Exception as exc:  # noqa: BLE001
            raise VideoUnavailable(f"cannot write {self.path}: {_one_line(exc)}") from None
        from blf_mujoco import __version__

        # The mark by which a later run knows this file as its own (blf_mujoco.outputs.is_generated).
        self._container.metadata["comment"] = f"blf-mujoco video {__version__}"
        self._stream = self._container.add_stream(codec, rate=rate)
        self._stream.width, self._stream.height = width, height
        self._stream.pix_fmt = "yuv420p"
        if codec == "libx264":
            self._stream.options = {"crf": str(crf), "preset": preset}
        self._av = av
        self.frames = 0
        self.rate = rate

    def write(self, rgb: np.ndarray) -> None:
        frame = self._av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Finish the file and put it in place."""
        if self._container is None:
            return
        try:
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
            self._container = None
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise

    def abort(self) -> None:
        """Drop the unfinished file (the run failed)."""
        if self._container is not None:
            try:
                self._container.close()
            except Exception:  # noqa: BLE001 - the file is dropped anyway
                pass
            self._container = None
        self._tmp.unlink(missing_ok=True)
