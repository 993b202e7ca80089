"""Writing frames to a video, atomically: :class:`VideoOutput` (H.264 MP4 or GIF, optionally PNG frames)."""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import cv2
import numpy as np


class VideoOutput:
    """Frames to an H.264 MP4 (or a GIF), atomically; optionally every N-th frame as a PNG.

    The video goes to a temporary file in the output's folder (``.NAME.tmp.mp4``, keeping a
    suffix that tells the container) and is renamed to ``out`` by :meth:`close`; :meth:`abort`
    (or leaving the ``with`` block by an exception) deletes it. The MP4 is encoded by the
    ``imageio-ffmpeg`` binary (libx264, yuv420p); if that is unavailable or fails to start, by
    OpenCV's ``mp4v`` writer, with a warning on stderr.

    Args:
        out: the file to write.
        size: ``(width, height)``.
        fps: frames per second.
        gif: write a GIF (Pillow) instead of an MP4.
        png_every: also write frames ``0, N, 2N, ...`` to ``<out stem>_frames/frame_00000.png``.
        threads: encoder threads (None: ffmpeg's choice).
    """

    def __init__(self, out: Path, size: tuple[int, int], fps: int, gif: bool = False, png_every: int | None = None, threads=None):
        self.out, self.size, self.fps, self.gif, self.png_every, self.threads = Path(out), size, fps, gif, png_every, threads
        self.tmp = self.out.with_name(f".{self.out.name}.tmp.{'gif' if gif else 'mp4'}")
        self.png_dir = self.out.with_name(f"{self.out.stem}_frames") if png_every else None
        self.frames = 0
        self._ffmpeg = self._cv2 = None
        self._gif: list = []
        self.encoder = "pillow-gif" if gif else None

    def __enter__(self) -> VideoOutput:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def _open(self, first: np.ndarray) -> None:
        gen = None
        try:
            import imageio_ffmpeg  # lazy: optional, its absence falls back to OpenCV below

            params = ["-f", "mp4", "-movflags", "+faststart"] + (["-threads", str(self.threads)] if self.threads else [])
            gen = imageio_ffmpeg.write_frames(
                str(self.tmp),
                self.size,
                fps=self.fps,
                codec="libx264",
                pix_fmt_out="yuv420p",
                macro_block_size=2,
                quality=6,
                ffmpeg_log_level="error",
                output_params=params,
            )
            gen.send(None)
            gen.send(first)
            self._ffmpeg, self.encoder = gen, "libx264"
            return
        except Exception as e:  # missing package or binary, no libx264, ffmpeg died at start
            if gen is not None:
                with contextlib.suppress(Exception):
                    gen.close()
            self._remove_tmp()
            print(f"warning: imageio-ffmpeg unavailable ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
                  "writing MPEG-4 part 2 (mp4v) with OpenCV instead of H.264", file=sys.stderr)  # fmt: skip
        self._cv2 = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(self.fps), self.size)
        if not self._cv2.isOpened():
            raise OSError(f"{self.out}: neither imageio-ffmpeg nor OpenCV could open a video writer")
        self.encoder = "mp4v"
        self._cv2.write(first[:, :, ::-1])

    def write(self, frame: np.ndarray) -> None:
        """Append one ``(H, W, 3)`` uint8 RGB frame."""
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        if frame.shape != (self.size[1], self.size[0], 3):
            raise ValueError(f"VideoOutput: frame shape {frame.shape} is not {(self.size[1], self.size[0], 3)}")
        if self.png_every and self.frames % self.png_every == 0:
            self._png(frame)
        if self.gif:
            from PIL import Image  # lazy: only GIFs need Pillow

            self._gif.append(Image.fromarray(frame).quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE))
        elif self._ffmpeg is None and self._cv2 is None:
            self._open(frame)
        elif self._ffmpeg is not None:
            self._ffmpeg.send(frame)
        else:
            self._cv2.write(frame[:, :, ::-1])
        self.frames += 1

    def _png(self, frame: np.ndarray) -> None:
        self.png_dir.mkdir(exist_ok=True)
        ok, buf = cv2.imencode(".png", frame[:, :, ::-1])
        if not ok:
            raise OSError(f"{self.png_dir}: could not encode a PNG")
        path = self.png_dir / f"frame_{self.frames:05d}.png"
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(buf.tobytes())
        os.replace(tmp, path)

    def close(self) -> None:
        """Finish the file and move it to ``out``."""
        if self.frames == 0:
            self.abort()
            raise OSError(f"{self.out}: no frames to write")
        if self.gif:
            first, *rest = self._gif
            first.save(self.tmp, format="GIF", save_all=True, append_images=rest, duration=1000 / self.fps, loop=0)
            self._gif = []
        elif self._ffmpeg is not None:
            self._ffmpeg.close()
            self._ffmpeg = None
        else:
            self._cv2.release()
            self._cv2 = None
        os.replace(self.tmp, self.out)

    def abort(self) -> None:
        """Stop encoding and delete the temporary file."""
        with contextlib.suppress(Exception):
            if self._ffmpeg is not None:
                self._ffmpeg.close()
        with contextlib.suppress(Exception):
            if self._cv2 is not None:
                self._cv2.release()
        self._ffmpeg = self._cv2 = None
        self._gif = []
        self._remove_tmp()

    def _remove_tmp(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.tmp.unlink()
