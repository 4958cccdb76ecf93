"""Marker names for the TRC export: the rig's bone names, or Pose2Sim's joint-centre names.

A TRC marker of skintrack is a bone head, a joint centre of the tracked skeleton. With the "bones" set
(the default) it is named after its bone (``upperleg01.L``, ``foot.R``, ...). With "pose2sim" the bones
whose head is one of the joint centres that Pose2Sim's skeletons name (HALPE_26, BODY_25, COCO and
COCO_133 in ``Pose2Sim/skeletons.py`` spell these alike, and so do the markers of Pose2Sim's OpenSim
model) take that name, so that Pose2Sim's scaling and inverse-kinematics setups find them: hip, knee
and ankle, shoulder, elbow and wrist on each side, and the base of the neck. Every other bone keeps its
own name, as it has no such counterpart (the table in docs/exports.md says why for each).

MakeHuman rigs (Anny, the built-in model) name the subject's left side ".L": facing +Z with +Y up (the
rest pose of `skintrack.conventions`), ".L" bones lie at +X, the subject's left
(tests/export/test_markers.py checks it on the models).
"""

from __future__ import annotations

from skintrack.errors import InputError

#: Marker naming schemes of the TRC export (`skintrack export --markers`).
MARKER_SETS = ("bones", "pose2sim")

#: Bone -> Pose2Sim name, only where the bone's head is that joint centre. Not here, so keeping their
#: bone names: root (its head is 9-30 mm from the midpoint of the hip joints, which Pose2Sim calls Hip
#: or CHip, on the Anny and built-in models), spine05/03/01, clavicle.L/R (the sternoclavicular end),
#: toe1-1.L/R (the ball of the foot, not the big-toe tip Pose2Sim's BigToe is), head (its head is the
#: top of the neck, not the top of the head Pose2Sim's Head is), and any other bone of a full rig.
POSE2SIM_MARKERS: dict[str, str] = {
    "upperleg01.L": "LHip",
    "lowerleg01.L": "LKnee",
    "foot.L": "LAnkle",
    "upperleg01.R": "RHip",
    "lowerleg01.R": "RKnee",
    "foot.R": "RAnkle",
    "upperarm01.L": "LShoulder",
    "lowerarm01.L": "LElbow",
    "wrist.L": "LWrist",
    "upperarm01.R": "RShoulder",
    "lowerarm01.R": "RElbow",
    "wrist.R": "RWrist",
    "neck01": "Neck",
}


def marker_names(bone_names: tuple[str, ...] | list[str], markers: str = "bones") -> tuple[str, ...]:
    """(B,) marker names for the bones `bone_names` (B,) under the naming scheme `markers` (MARKER_SETS).

    Raises InputError for an unknown scheme, or when renaming would give two markers the same name.
    """
    if markers not in MARKER_SETS:
        raise InputError(f"marker names must be one of {', '.join(MARKER_SETS)}, got {markers!r}")
    names = tuple(bone_names) if markers == "bones" else tuple(POSE2SIM_MARKERS.get(n, n) for n in bone_names)
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise InputError(f"{markers} marker names are not unique for these bones: {', '.join(twice)}")
    return names
