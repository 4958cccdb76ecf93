"""`Camera`: a calibrated pinhole camera with OpenCV distortion, projection and its analytic Jacobian.

Frames, axes and pixel centres are those of `skintrack.conventions` (OpenCV camera frame, extrinsics
``cam_from_world``, pixel centres at integer coordinates). Only the calibration itself is stored; the
rotation, translation, centre and inverse transforms are derived on demand.

Projection of a world point X (3,):
    x_cam = R X + T,  (x, y) = (x_cam / z_cam, y_cam / z_cam),  (x_d, y_d) = distort(x, y),
    [u, v, 1]^T = K [x_d, y_d, 1]^T   (K may carry a skew term K[0, 1]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skintrack.camera import distortion

#: Tolerance on the orthonormality of the rotation block of `cam_from_world`.
RIGID_ATOL = 1e-6


def _frozen_array(a, shape: tuple[int, ...] | None, what: str) -> np.ndarray:
    arr = np.array(a, dtype=np.float64)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} has non-finite entries")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera.

    Attributes:
        name: camera name (as in the calibration file and the take's video names).
        width, height: image size in pixels.
        K: (3, 3) float64 intrinsic matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]], pixels.
        dist: (n,) float64 OpenCV distortion coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6]]),
            n in (0, 4, 5, 8).
        cam_from_world: (4, 4) float64 rigid transform, x_cam = R X_world + T, metres.

    Arrays are copied and made read-only on construction. Invalid values raise ValueError (file
    readers turn that into `InputError` naming the file).
    """

    name: str
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    cam_from_world: np.ndarray

    def __post_init__(self) -> None:
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"camera {self.name}: image size must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        K = _frozen_array(self.K, (3, 3), f"camera {self.name}: K")
        if not (np.allclose(K[2], [0.0, 0.0, 1.0]) and K[1, 0] == 0.0 and K[0, 0] > 0 and K[1, 1] > 0):
            raise ValueError(f"camera {self.name}: K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        dist = _frozen_array(np.asarray(self.dist, dtype=np.float64).reshape(-1), None, f"camera {self.name}: dist")
        if dist.size not in distortion.ACCEPTED_LENGTHS:
            raise ValueError(
                f"camera {self.name}: dist must have {'/'.join(map(str, distortion.ACCEPTED_LENGTHS))} "
                f"coefficients, got {dist.size}"
            )
        M = _frozen_array(self.cam_from_world, (4, 4), f"camera {self.name}: cam_from_world")
        R = M[:3, :3]
        if not (
            np.allclose(M[3], [0.0, 0.0, 0.0, 1.0])
            and np.allclose(R @ R.T, np.eye(3), atol=RIGID_ATOL)
            and np.linalg.det(R) > 0
        ):
            raise ValueError(f"camera {self.name}: cam_from_world must be a rigid transform (rotation with det +1)")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "cam_from_world", M)

    # ----- derived values (never stored) -----

    @property
    def R(self) -> np.ndarray:
        """(3, 3) float64 rotation cam_from_world."""
        return self.cam_from_world[:3, :3]

    @property
    def T(self) -> np.ndarray:
        """(3,) float64 translation of cam_from_world, metres."""
        return self.cam_from_world[:3, 3]

    @property
    def world_from_cam(self) -> np.ndarray:
        """(4, 4) float64 inverse of cam_from_world."""
        out = np.eye(4)
        out[:3, :3] = self.R.T
        out[:3, 3] = -self.R.T @ self.T
        return out

    @property
    def center_world(self) -> np.ndarray:
        """(3,) float64 optical centre in the world frame, -R^T T, metres."""
        return -self.R.T @ self.T

    @property
    def focal(self) -> tuple[float, float]:
        """(fx, fy) in pixels."""
        return float(self.K[0, 0]), float(self.K[1, 1])

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.width, self.height

    # ----- helpers returning new cameras -----

    def with_cam_from_world(self, cam_from_world: np.ndarray) -> "Camera":
        """The same intrinsics at another pose; cam_from_world: (4, 4) float64."""
        return Camera(self.name, self.width, self.height, self.K, self.dist, cam_from_world)

    def transformed(self, world2_from_world: np.ndarray) -> "Camera":
        """This camera expressed in another world frame; world2_from_world: (4, 4) float64 rigid."""
        world2_from_world = np.asarray(world2_from_world, dtype=np.float64)
        return self.with_cam_from_world(self.cam_from_world @ np.linalg.inv(world2_from_world))

    def _image_mapped(self, width: int, height: int, sx: float, sy: float, ox: float = 0.0,
                      oy: float = 0.0) -> "Camera":
        """The camera for its images mapped to `width` x `height` by u' = sx (u + 0.5) - 0.5 + ox and
        v' = sy (v + 0.5) - 0.5 + oy (pixel centres at integer coordinates): what every change of the
        images below is."""
        S = np.array([[sx, 0.0, 0.5 * sx - 0.5 + ox], [0.0, sy, 0.5 * sy - 0.5 + oy], [0.0, 0.0, 1.0]])
        return Camera(self.name, int(width), int(height), S @ self.K, self.dist, self.cam_from_world)

    def scaled(self, factor: float) -> "Camera":
        """The camera for images resized by `factor` (e.g. 0.5 for half resolution).

        Pixel centres stay at integer coordinates: u' = factor (u + 0.5) - 0.5.
        """
        return self._image_mapped(round(self.width * factor), round(self.height * factor), factor, factor)

    def resized(self, width: int, height: int) -> "Camera":
        """The camera for its images resized to exactly `width` x `height` (each axis by its own factor).

        Pixel centres stay at integer coordinates: u' = sx (u + 0.5) - 0.5, v' = sy (v + 0.5) - 0.5.
        """
        return self._image_mapped(width, height, width / self.width, height / self.height)

    def shifted(self, du: float, dv: float) -> "Camera":
        """The camera whose projections are this one's moved by (du, dv) pixels: the principal point
        (cx, cy) becomes (cx + du, cy + dv); size, distortion and pose stay."""
        return self._image_mapped(self.width, self.height, 1.0, 1.0, du, dv)

    def fitted(self, width: int, height: int) -> "Camera":
        """The camera for its images scaled by one factor to fit inside `width` x `height` and centred,
        the rest of the frame padding (letterbox or pillarbox bars): s = min(width / self.width,
        height / self.height), u' = s (u + 0.5) - 0.5 + (width - s self.width) / 2, and v' likewise.
        With the aspect ratio unchanged it is `resized`.
        """
        s = min(width / self.width, height / self.height)
        return self._image_mapped(width, height, s, s, 0.5 * (width - s * self.width), 0.5 * (height - s * self.height))

    # ----- projection -----

    def to_cam(self, points_world: np.ndarray) -> np.ndarray:
        """points_world: (N, 3) float64, world frame -> (N, 3) float64 in the camera frame."""
        points_world = np.asarray(points_world, dtype=np.float64)
        return points_world @ self.R.T + self.T

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Pixel coordinates of world points.

        Args:
            points_world: (N, 3) float64, world frame, metres.

        Returns:
            (N, 2) float64 pixel coordinates (u, v); rows for points with z_cam <= 0 (at or behind
            the camera) are NaN.
        """
        p = self.to_cam(points_world)
        z = p[:, 2]
        valid = z > 0
        inv_z = np.divide(1.0, z, out=np.full_like(z, np.nan), where=valid)
        x, y = p[:, 0] * inv_z, p[:, 1] * inv_z
        if self.dist.size and np.any(self.dist):
            x, y = distortion.distort(x, y, distortion.full_coefficients(self.dist))
        K = self.K
        uv = np.empty((p.shape[0], 2))
        uv[:, 0] = K[0, 0] * x + K[0, 1] * y + K[0, 2]
        uv[:, 1] = K[1, 1] * y + K[1, 2]
        return uv

    def project_with_jacobian(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Projection, its Jacobian with respect to the world point, and depth.

        Args:
            points_world: (N, 3) float64, world frame, metres.

        Returns:
            uv: (N, 2) float64 pixels (NaN rows where z_cam <= 0);
            J: (N, 2, 3) float64, d uv / d X_world in pixels per metre (NaN rows where z_cam <= 0);
            z_cam: (N,) float64 depth along the optical axis, metres.
        """
        p = self.to_cam(points_world)
        n = p.shape[0]
        z = p[:, 2]
        valid = z > 0
        inv_z = np.divide(1.0, z, out=np.full_like(z, np.nan), where=valid)
        x, y = p[:, 0] * inv_z, p[:, 1] * inv_z
        K = self.K
        fx, s, fy = K[0, 0], K[0, 1], K[1, 1]
        if self.dist.size and np.any(self.dist):
            xd, yd, a, b, c, d = distortion.distort_with_jacobian(x, y, distortion.full_coefficients(self.dist))
            # d uv / d (x, y) = K2 @ D with K2 = [[fx, s], [0, fy]].
            m00, m01 = fx * a + s * c, fx * b + s * d
            m10, m11 = fy * c, fy * d
        else:
            xd, yd = x, y
            m00, m01 = np.full(n, fx), np.full(n, s)
            m10, m11 = np.zeros(n), np.full(n, fy)
        uv = np.empty((n, 2))
        uv[:, 0] = fx * xd + s * yd + K[0, 2]
        uv[:, 1] = fy * yd + K[1, 2]
        # d (x, y) / d p_cam = [[1/z, 0, -x/z], [0, 1/z, -y/z]]; chain to A = d uv / d p_cam (N, 2, 3).
        A = np.empty((n, 2, 3))
        A[:, 0, 0] = m00 * inv_z
        A[:, 0, 1] = m01 * inv_z
        A[:, 0, 2] = -(m00 * x + m01 * y) * inv_z
        A[:, 1, 0] = m10 * inv_z
        A[:, 1, 1] = m11 * inv_z
        A[:, 1, 2] = -(m10 * x + m11 * y) * inv_z
        J = (A.reshape(2 * n, 3) @ self.R).reshape(n, 2, 3)  # one (2N, 3) x (3, 3) product: fast
        return uv, J, z

    def unproject(self, uv: np.ndarray, z_cam: np.ndarray) -> np.ndarray:
        """World points seen at pixels `uv` at depth `z_cam` (inverse of `project`; undistorts iteratively).

        Args:
            uv: (N, 2) float64 pixel coordinates.
            z_cam: (N,) float64 depth along the optical axis (camera-frame Z), metres.

        Returns:
            (N, 3) float64 points in the world frame.
        """
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        z_cam = np.broadcast_to(np.asarray(z_cam, dtype=np.float64), (uv.shape[0],))
        K = self.K
        yd = (uv[:, 1] - K[1, 2]) / K[1, 1]
        xd = (uv[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        if self.dist.size and np.any(self.dist):
            x, y = distortion.undistort(xd, yd, distortion.full_coefficients(self.dist))
        else:
            x, y = xd, yd
        p = np.stack([x * z_cam, y * z_cam, z_cam], axis=1)
        return (p - self.T) @ self.R

    def rays_world(self, uv: np.ndarray) -> np.ndarray:
        """Unit viewing directions in the world frame for pixels uv: (N, 2) float64 -> (N, 3) float64."""
        d = self.unproject(uv, np.ones(np.asarray(uv).reshape(-1, 2).shape[0])) - self.center_world
        return d / np.linalg.norm(d, axis=1, keepdims=True)
