"""Small rotation helpers over numpy arrays (no mathutils in the backend)."""
from __future__ import annotations

import numpy as np


def axis_angle(axis, angle) -> np.ndarray:
    """Rotation matrices for unit ``axis (..., 3)`` and ``angle (...)`` in radians (Rodrigues)."""
    axis = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    out = np.empty(np.broadcast(x, angle).shape + (3, 3))
    out[..., 0, 0] = c + x * x * C
    out[..., 0, 1] = x * y * C - z * s
    out[..., 0, 2] = x * z * C + y * s
    out[..., 1, 0] = y * x * C + z * s
    out[..., 1, 1] = c + y * y * C
    out[..., 1, 2] = y * z * C - x * s
    out[..., 2, 0] = z * x * C - y * s
    out[..., 2, 1] = z * y * C + x * s
    out[..., 2, 2] = c + z * z * C
    return out


def rotvec_to_matrix(rotvec) -> np.ndarray:
    """Rotation vector ``(..., 3)`` -> matrix ``(..., 3, 3)``."""
    rotvec = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rotvec, axis=-1)
    safe = np.where(angle > 1e-300, angle, 1.0)
    axis = rotvec / safe[..., None]
    axis = np.where((angle > 1e-300)[..., None], axis, np.array([1.0, 0.0, 0.0]))
    return axis_angle(axis, angle)


def left_jacobian(rotvec) -> np.ndarray:
    """``(3, 3)`` left Jacobian of the rotation vector ``phi``: ``exp(phi + d) = exp(J d) exp(phi)`` to first
    order in ``d``, so a change ``d`` of the vector turns what the rotation carries about ``J d``
    (``I + (1 - cos a) / a^2 K + (a - sin a) / a^3 K^2``, ``K`` the cross-product matrix of ``phi``, ``a`` its
    norm; its series below 1e-4 rad)."""
    phi = np.asarray(rotvec, dtype=float)
    a = float(np.linalg.norm(phi))
    K = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    if a < 1e-4:
        c1, c2 = 0.5 - a * a / 24.0, 1.0 / 6.0 - a * a / 120.0
    else:
        c1, c2 = (1.0 - np.cos(a)) / (a * a), (a - np.sin(a)) / a ** 3
    return np.eye(3) + c1 * K + c2 * (K @ K)


def matrix_to_rotvec(R) -> np.ndarray:
    """Matrix ``(..., 3, 3)`` -> rotation vector ``(..., 3)``, angle in [0, pi]."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        # one matrix (the fit's root, the forearm's twist: thousands of calls): from its trace and skew part,
        # unless the angle nears 0 or pi, where the skew part vanishes and scipy's quaternion route keeps
        # the precision and the axis
        c = min(max(0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0), -1.0), 1.0)
        angle = np.arccos(c)
        s = np.sin(angle)
        if s >= 1e-9 and c > -0.9:
            return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) * (angle / (2.0 * s))
    flat = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec()
    return flat.reshape(R.shape[:-2] + (3,))


def project_to_rotation(M) -> np.ndarray:
    """Nearest rotation to each ``(..., 3, 3)`` matrix (polar decomposition through the SVD)."""
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt
