"""Video of the simulated cell: a hook renders a fixed view every 1/fps s of simulated time into an MP4.

Uses MuJoCo's offscreen renderer (EGL/OSMesa, as the depth camera) and OpenCV's video writer. Where no GL context
can be made, :class:`VideoRecorder` raises ``RuntimeError`` naming what to install; callers can skip the video.
"""

from __future__ import annotations

from pathlib import Path

import mujoco

from harnesspick.sim.engine import Simulation


class VideoRecorder:
    """Records ``sim`` from a free camera looking at ``lookat`` (world frame) until :meth:`close`."""

    def __init__(
        self, sim: Simulation, path: str | Path, *, fps: float = 15.0, size: tuple[int, int] = (640, 480),
        lookat: tuple[float, float, float] = (0.0, -0.28, 0.95), distance: float = 1.9, azimuth: float = 150.0,
        elevation: float = -30.0,
    ):
        if fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.sim, self.path, self.fps = sim, Path(path), float(fps)
        w, h = size
        try:
            self._renderer = mujoco.Renderer(sim.model, height=h, width=w)
        except Exception as e:  # noqa: BLE001 - any GL failure means: no video, said plainly
            raise RuntimeError(
                f"no offscreen OpenGL for the video ({e}); install EGL or OSMesa (e.g. `apt-get install libegl1`)"
            ) from e
        self._cam = mujoco.MjvCamera()
        self._cam.lookat[:] = lookat
        self._cam.distance, self._cam.azimuth, self._cam.elevation = distance, azimuth, elevation
        import cv2

        self.path.parent.mkdir(parents=True, exist_ok=True)
        # (cv2.VideoWriter_fourcc exists at runtime; the cv2 stubs only declare VideoWriter.fourcc)
        self._writer = cv2.VideoWriter(
            str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h)  # type: ignore[attr-defined]
        )
        if not self._writer.isOpened():
            self._renderer.close()
            raise RuntimeError(f"OpenCV cannot write {self.path} (mp4v codec unavailable)")
        self.n_frames = 0
        self._closed = False
        sim.add_hook(1.0 / self.fps, self.capture)

    def capture(self) -> None:
        """Render one frame now and append it to the file (called by the simulation hook)."""
        if self._closed:
            return
        import cv2

        self._renderer.update_scene(self.sim.data, camera=self._cam)
        self._writer.write(cv2.cvtColor(self._renderer.render(), cv2.COLOR_RGB2BGR))
        self.n_frames += 1

    def close(self) -> Path | None:
        """Stop recording and finish the MP4; returns its path (None, and no file, if no frame was captured)."""
        if not self._closed:
            self._closed = True
            self.sim.remove_hooks_of(self)
            self._writer.release()
            self._renderer.close()
            if self.n_frames == 0:
                self.path.unlink(missing_ok=True)
        return self.path if self.n_frames else None
