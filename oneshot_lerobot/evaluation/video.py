"""MP4 videos of evaluation episodes, written frame by frame as the episode runs.

Why streaming: an episode is hundreds of 640x480 frames; encoding as they come keeps memory flat, where
`lerobot-eval` stacks every frame of an episode first. H.264 (libx264, yuv420p) plays in every browser and viewer;
PyAV's bundled FFmpeg has it, so no system FFmpeg is needed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

VIDEO_FPS = 30  # the env's control rate: one frame per step
VIDEO_CODEC = "libx264"
VIDEO_CRF = "23"  # libx264's default quality
VIDEO_PRESET = "veryfast"  # an eval video of 177 frames: 0.9 s against 1.7 s at libx264's "medium", 5% smaller here


class EpisodeVideo:
    """`add(frame)` RGB uint8 (H, W, 3) frames, then `close()`; odd sizes are cropped to even (yuv420p needs it)."""

    def __init__(self, path: Path, fps: float = VIDEO_FPS) -> None:
        self.path = Path(path)
        from fractions import Fraction

        self.fps = Fraction(fps).limit_denominator(1001)  # e.g. 10 Hz for a camera every 3rd step of 30 Hz
        self._container = None
        self._stream = None
        self.frames = 0

    def add(self, frame: np.ndarray) -> None:
        import av

        if self._container is None:
            _quiet_ffmpeg()
        frame = np.ascontiguousarray(frame[: frame.shape[0] // 2 * 2, : frame.shape[1] // 2 * 2, :3])
        if self._container is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._container = av.open(str(self.path), mode="w")
            self._stream = self._container.add_stream(VIDEO_CODEC, rate=self.fps)
            self._stream.width, self._stream.height = frame.shape[1], frame.shape[0]
            self._stream.pix_fmt = "yuv420p"
            self._stream.options = {"crf": VIDEO_CRF, "preset": VIDEO_PRESET}
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._container is None:
            return
        _quiet_ffmpeg()
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        # libx264 prints its statistics when its context is freed, i.e. when the stream object goes: drop it now,
        # while FFmpeg is quiet (LeRobot's encoder threads may turn its logging back up later)
        self._container = self._stream = None

    def __enter__(self) -> EpisodeVideo:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _quiet_ffmpeg() -> None:
    """FFmpeg's own logging, which LeRobot's encoder restores (libx264 prints a page of statistics on close)."""
    import av.logging

    av.logging.set_level(av.logging.ERROR)


def video_name(episode_index: int) -> str:
    """`lerobot-eval`'s file naming, so its users find the videos where they expect them."""
    return f"eval_episode_{episode_index}.mp4"
