"""One tolerance table for the whole test suite."""

#: Relative error allowed between an analytic Jacobian and central finite differences (float64).
JACOBIAN_RTOL = 1e-6
#: Step for central finite differences in float64.
FD_STEP = 1e-6
#: Rotation matrices / rigid transforms compared entrywise.
ROTATION_ATOL = 1e-10
#: Bind-pose consistency of imported glTF rigs (node world transforms x inverse bind matrices).
BIND_POSE_ATOL = 1e-5
#: Calibration file round trips.
CALIB_ATOL = 1e-9


def relative_error(analytic, numeric) -> float:
    """max |a - n| / max(max |n|, 1e-12): the figure compared against JACOBIAN_RTOL."""
    import numpy as np

    a = np.asarray(analytic, dtype=np.float64)
    n = np.asarray(numeric, dtype=np.float64)
    return float(np.max(np.abs(a - n)) / max(float(np.max(np.abs(n))), 1e-12))
