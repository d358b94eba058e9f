"""Episode videos from the env's third-person camera, one frame per primitive.

Rendering during a primitive costs seconds (see the platform notes), so a video holds the frame
after ``reset`` and one after every ``step`` (the end of a grasp or place primitive): an episode of
n attempts gives n + 1 frames, shown ``fps`` per second (default 1). Each frame gets a caption bar
below the picture: the episode key, the instruction, and what the last attempt did. The frame size is
the env's render camera (``graspenvs-eval --video-size``, default 320 px).

MP4 (H.264) through imageio's ffmpeg plugin (``imageio-ffmpeg`` bundles the encoder); GIF through
Pillow where ffmpeg is not available, or when asked for.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from eval.captions import artefact_path, describe_attempt, object_labels

__all__ = ["CAPTION_HEIGHT", "EpisodeVideo", "VideoObserver", "caption_frame", "default_video_format"]

CAPTION_HEIGHT = 48  # px added below each frame (3 lines); keeps frame heights a multiple of 16 (H.264)
CAPTION_FONT_SIZE = 13  # px
VideoFormat = Literal["mp4", "gif"]


def default_video_format() -> VideoFormat:
    """``"mp4"`` when imageio's ffmpeg encoder is installed, else ``"gif"``."""
    return "mp4" if importlib.util.find_spec("imageio_ffmpeg") is not None else "gif"


def caption_frame(frame: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 with a black bar of :data:`CAPTION_HEIGHT` px and up to three text lines below."""
    frame = np.asarray(frame, dtype=np.uint8)
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) RGB frame, got shape {frame.shape}")
    h, w, _ = frame.shape
    canvas = Image.new("RGB", (w, h + CAPTION_HEIGHT))
    canvas.paste(Image.fromarray(frame), (0, 0))
    draw = ImageDraw.Draw(canvas)
    font = ImageFont.load_default(size=CAPTION_FONT_SIZE)
    for i, line in enumerate(list(lines)[:3]):
        text = line
        while text and draw.textlength(text, font=font) > w - 10:  # cut to the frame width
            text = text[:-2] + "…"
        draw.text((5, h + 2 + i * (CAPTION_FONT_SIZE + 2)), text, fill=(255, 255, 255), font=font)
    return np.asarray(canvas)


class EpisodeVideo:
    """Frames of one episode written to ``path`` (``.mp4`` or ``.gif`` by ``fmt``; the suffix is set).

    MP4 frames stream to the ffmpeg encoder as they are added (it runs in its own process); a GIF is
    written at :meth:`close`. All frames must have the same size.
    """

    def __init__(self, path: str | Path, fps: float = 1.0, fmt: VideoFormat | None = None):
        if fps <= 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self.fmt: VideoFormat = fmt or default_video_format()
        if self.fmt not in ("mp4", "gif"):
            raise ValueError(f"video format must be 'mp4' or 'gif', got {self.fmt!r}")
        self.path = Path(path).with_suffix(f".{self.fmt}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps = float(fps)
        self.frames_written = 0
        self._shape: tuple[int, ...] | None = None
        self._gif_frames: list[Image.Image] = []
        self._writer = None

    def add(self, frame: np.ndarray) -> None:
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        if self._shape is None:
            self._shape = frame.shape
        elif frame.shape != self._shape:
            raise ValueError(f"frame shape {frame.shape} differs from the first frame's {self._shape}")
        if self.fmt == "mp4":
            if self._writer is None:
                import imageio.v2 as imageio

                self._writer = imageio.get_writer(self.path, format="FFMPEG", fps=self.fps, codec="libx264",
                                                  quality=7, macro_block_size=16, ffmpeg_log_level="error",
                                                  output_params=["-preset", "ultrafast"])  # 2.5x less CPU
            self._writer.append_data(frame)
        else:
            self._gif_frames.append(Image.fromarray(frame))
        self.frames_written += 1

    def close(self) -> Path | None:
        """Finish the file; returns its path (None when no frame was added, then nothing is written)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            return self.path
        if self._gif_frames:
            first, *rest = self._gif_frames
            first.save(self.path, save_all=True, append_images=rest, duration=int(1000 / self.fps), loop=0)
            self._gif_frames = []
            return self.path
        return None


class VideoObserver:
    """:class:`~eval.observer.EpisodeObserver` writing ``out_dir/<episode key>.mp4`` (or ``.gif``).

    The env must render ``rgb_array`` frames (``gym.make(..., render_mode="rgb_array")``).
    """

    def __init__(self, out_dir: str | Path, env: gym.Env, fps: float = 1.0, fmt: VideoFormat | None = None):
        if env.unwrapped.render_mode != "rgb_array":
            raise ValueError("a video needs an env made with render_mode='rgb_array', "
                             f"this one has render_mode={env.unwrapped.render_mode!r}")
        self.out_dir, self.env, self.fps, self.fmt = Path(out_dir), env, fps, fmt
        self._video: EpisodeVideo | None = None
        self._title: list[str] = []
        self._labels: list[str] = []
        self.last_path: Path | None = None

    def _frame(self, status: str) -> None:
        assert self._video is not None
        self._video.add(caption_frame(self.env.render(), [*self._title, status]))

    def on_reset(self, obs: Mapping, info: Mapping, spec) -> None:
        if self._video is not None:
            self._video.close()
        self._video = EpisodeVideo(artefact_path(self.out_dir, spec.key, ".mp4"), self.fps, self.fmt)
        self._labels = object_labels(self.env, info)
        self._title = [spec.key, f"\"{info.get('instruction', '')}\""]
        self._frame(f"start: {info.get('objects_initial', '?')} objects on the table")

    def on_step(self, obs_before, proposals, choice, obs_after, info, attempt_record) -> None:
        k = attempt_record.get("attempt", "?")
        _, what = describe_attempt(attempt_record, self._labels)
        if info.get("termination"):  # the last frame: say how the episode ended
            self._title[0] = f"{self._title[0]}  ·  episode: {info['termination']}"
        self._frame(f"attempt {k}: {what}")

    def on_end(self, record) -> None:
        if self._video is not None:
            self.last_path = self._video.close()
            self._video = None
