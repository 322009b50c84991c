"""The camera: an orbit about the face, perspective projection, and pixel projection of points.

The default framing is a video call's: head and shoulders, the face centred
and upright, looking into the camera. `project` maps model points to pixel
coordinates (x right, y down, top row 0) so measures can find the mouth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class Camera:
    yaw_deg: float = 0.0  # orbit about the vertical axis (positive: camera moves to the face's left)
    pitch_deg: float = 0.0  # orbit up (positive: camera above)
    distance: float = 6.2
    target: tuple[float, float, float] = (0.0, -0.16, 0.25)
    fov_deg: float = 27.0  # vertical field of view
    near: float = 1.0
    far: float = 20.0

    def orbit(self, d_yaw: float, d_pitch: float) -> Camera:
        pitch = min(max(self.pitch_deg + d_pitch, -60.0), 60.0)
        return replace(self, yaw_deg=(self.yaw_deg + d_yaw) % 360.0, pitch_deg=pitch)

    def zoom(self, factor: float) -> Camera:
        return replace(self, distance=min(max(self.distance * factor, 2.5), 15.0))

    def eye(self) -> npt.NDArray[np.float64]:
        yaw, pitch = math.radians(self.yaw_deg), math.radians(self.pitch_deg)
        offset = np.array([math.sin(yaw) * math.cos(pitch), math.sin(pitch), math.cos(yaw) * math.cos(pitch)])
        position: npt.NDArray[np.float64] = np.asarray(self.target) + self.distance * offset
        return position

    def view(self) -> npt.NDArray[np.float64]:
        eye = self.eye()
        f = np.asarray(self.target) - eye
        f /= np.linalg.norm(f)
        s = np.cross(f, (0.0, 1.0, 0.0))
        s /= np.linalg.norm(s)
        u = np.cross(s, f)
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -m[:3, :3] @ eye
        return m

    def projection(self, aspect: float) -> npt.NDArray[np.float64]:
        t = 1.0 / math.tan(math.radians(self.fov_deg) / 2)
        n, f = self.near, self.far
        m = np.zeros((4, 4))
        m[0, 0] = t / aspect
        m[1, 1] = t
        m[2, 2] = (f + n) / (n - f)
        m[2, 3] = 2 * f * n / (n - f)
        m[3, 2] = -1.0
        return m

    def view_projection(self, aspect: float) -> npt.NDArray[np.float64]:
        return self.projection(aspect) @ self.view()

    def project(self, points: np.ndarray, width: int, height: int) -> npt.NDArray[np.float64]:
        """(N, 2) pixel coordinates (x right, y down) of model points."""
        pts = np.atleast_2d(np.asarray(points, np.float64))
        clip = np.c_[pts, np.ones(len(pts))] @ self.view_projection(width / height).T
        ndc = clip[:, :2] / clip[:, 3:4]
        pixels: npt.NDArray[np.float64] = np.c_[(ndc[:, 0] + 1) * 0.5 * width, (1 - ndc[:, 1]) * 0.5 * height]
        return pixels
