"""Forward kinematics along the bone tree (numba): local bone transforms composed from the root down.

Bones are ordered parents first (`Rig.parents[b] < b`, -1 for a root), so one pass in bone order
composes every chain.
"""

from __future__ import annotations

import numba
import numpy as np

from skintrack.kernels import readonly


@numba.njit(cache=True, nogil=True)
def _compose(R_local, t_local, parents, out):
    F, B = R_local.shape[0], R_local.shape[1]
    for f in range(F):
        for b in range(B):
            p = parents[b]
            for i in range(3):
                if p < 0:
                    for j in range(3):
                        out[f, b, i, j] = R_local[f, b, i, j]
                    out[f, b, i, 3] = t_local[f, b, i]
                else:
                    t = out[f, p, i, 3]
                    for k in range(3):
                        t += out[f, p, i, k] * t_local[f, b, k]
                    out[f, b, i, 3] = t
                    for j in range(3):
                        s = 0.0
                        for k in range(3):
                            s += out[f, p, i, k] * R_local[f, b, k, j]
                        out[f, b, i, j] = s
            out[f, b, 3, 0] = 0.0
            out[f, b, 3, 1] = 0.0
            out[f, b, 3, 2] = 0.0
            out[f, b, 3, 3] = 1.0


def compose_chains(R_local: np.ndarray, t_local: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """model_from_bone (..., B, 4, 4) float64 from each bone's parent_from_bone rotation R_local (..., B, 3, 3)
    and translation t_local (..., B, 3) float64; parents (B,) int, parents before children, -1 for a root."""
    lead = R_local.shape[:-3]
    B = R_local.shape[-3]
    R = np.ascontiguousarray(R_local, dtype=np.float64).reshape(-1, B, 3, 3)
    t = readonly(np.reshape(t_local, (-1, B, 3)), np.float64)
    out = np.empty((R.shape[0], B, 4, 4))
    _compose(R, t, readonly(parents, np.int64), out)
    return out.reshape(lead + (B, 4, 4))
