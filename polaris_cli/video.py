"""Video without a display: pybullet's TinyRenderer (CPU) in DIRECT mode, via imageio.

``VideoRecorder(path)`` renders a frame whenever simulated time passes the next frame
time (``fps``, default 25) with a camera that follows the torso, and writes the file
on ``close()`` (atomically: temp file then rename).  ``.gif`` works out of the box
(Pillow); ``.mp4`` needs the ``imageio-ffmpeg`` package, and says so if it is
missing.  Used by ``polaris walk --video`` and, later, ``polaris push --video``.
"""

from __future__ import annotations

import importlib.util
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli.errors import ParameterError
from polaris_cli.output import check_out_file

FORMATS = (".gif", ".mp4")


def check_video_path(path: Path | str) -> Path:
    """The path if its format can be written here, else a ParameterError saying why."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in FORMATS:
        raise ParameterError(f"--video {path}: unknown format '{ext}'; use .gif or .mp4")
    if ext == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise ParameterError(f"--video {path}: writing .mp4 needs imageio-ffmpeg "
                             "(pip install imageio-ffmpeg); or write a .gif")

    return check_out_file(path, "--video")


class VideoRecorder:
    """Frames of a pybullet backend's world, rendered off-screen, written on close()."""

    def __init__(self, path: Path | str, fps: float = 25.0, size: tuple[int, int] = (480, 360),
                 distance: float = 1.6, yaw: float = 45.0, pitch: float = -15.0) -> None:
        self.path = check_video_path(path)
        if fps <= 0:
            raise ParameterError(f"video fps = {fps}; it must be > 0")
        self.fps, self.size = float(fps), size
        self.distance, self.yaw, self.pitch = distance, yaw, pitch
        self.frames: list[np.ndarray] = []
        self._next_t = 0.0

    def capture(self, backend: Any, t: float | None = None) -> None:
        """Render a frame if simulated time ``t`` (default backend.t) reached the next one."""
        t = backend.t if t is None else t
        if t + 1e-9 < self._next_t:
            return
        self._next_t += 1.0 / self.fps
        self.frames.append(self.render(backend))

    def render(self, backend: Any) -> np.ndarray:
        """One RGB frame (h, w, 3) of the scene, camera on the torso."""
        p, cid = backend.p, backend.cid
        target, _ = backend.torso_pose()
        w, h = self.size
        view = p.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[float(target[0]), float(target[1]), 0.3],
            distance=self.distance, yaw=self.yaw, pitch=self.pitch, roll=0, upAxisIndex=2)
        proj = p.computeProjectionMatrixFOV(fov=50, aspect=w / h, nearVal=0.05, farVal=20)
        img = p.getCameraImage(w, h, view, proj, renderer=p.ER_TINY_RENDERER,
                               physicsClientId=cid)
        rgba = np.reshape(np.asarray(img[2], dtype=np.uint8), (h, w, 4))
        return rgba[:, :, :3].copy()

    def close(self) -> Path | None:
        """Write the frames (nothing if there are none); returns the path written."""
        if not self.frames:
            return None
        import imageio.v2 as imageio

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=self.path.suffix,
                                   dir=self.path.parent)
        os.close(fd)
        try:
            if self.path.suffix.lower() == ".gif":
                imageio.mimsave(tmp, self.frames, duration=1.0 / self.fps, loop=0)
            else:
                imageio.mimsave(tmp, self.frames, fps=self.fps)
            os.replace(tmp, self.path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return self.path
