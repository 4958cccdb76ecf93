"""Conventions used everywhere in skintrack, written once.

Letters in shapes (docstrings and comments):
    F frames, C cameras, B bones, V vertices, T triangles, D degrees of freedom, N points,
    K skin influences per vertex, H x W image height x width.

Units: metres for lengths, radians inside the code (degrees only in human-edited files such as the
DoF spec YAML, converted on reading), seconds for time.

Frames and transforms:
    * A transform is named ``target_from_source``: a 4x4 homogeneous matrix (float64) with
      ``x_target = target_from_source @ x_source``; ``a_from_c = a_from_b @ b_from_c``.
    * ``model``: the skinned model's own frame as stored in its file (glTF: +Y up, subject facing +Z,
      metres). Bone frames: each bone's frame has its origin at the bone's head (the joint).
      ``model_from_bone`` (B, 4, 4) places bones; ``model_from_bone_rest`` is the bind pose.
    * ``world``: the studio frame of the take's calibration (the sample takes: +Z up, floor z = 0).
      ``world_from_model`` places the model in the studio (init.json).
    * ``cam``: OpenCV camera frame, +X right, +Y down, +Z forward (viewing direction).
      Extrinsics are ``cam_from_world``: x_cam = R @ X_world + T.

Images and pixels (OpenCV's convention): pixel (u, v) = (column, row) has its centre at integer
coordinates; the image covers [-0.5, W - 0.5] x [-0.5, H - 0.5]. Colour images are (H, W, 3) uint8
in BGR order (as OpenCV reads and writes them); masks are (H, W) bool or uint8 {0, 255} on disk.

Rotations: axis-angle vectors (exponential map coordinates) omega (3,), R = exp([omega]x);
``skintrack.geometry.so3`` has exp/log and their Jacobians. Matrices act on column vectors.

Pose vector theta (D,) float64: the model's degrees of freedom in the order of ``model.dof_names``;
rotational DoFs in radians, translational DoFs in metres. A bone's rotation is the exp map of its DoFs;
an angle a about unit axis n is also the angle a - 2 pi about n. Where that rotation is free (three
orthonormal axes, limits containing [-pi, pi]: the root), poses are kept in the form of angle <= pi
(``BodyModel.canonical``), and differences of poses are taken between the nearest equivalent forms
(``BodyModel.nearest_equivalent``).
"""

#: Pixel-centre convention: pixel (u, v) covers [u - 0.5, u + 0.5) x [v - 0.5, v + 0.5).
PIXEL_CENTER_OFFSET = 0.0

#: World up of skintrack's takes (their calibrations are +Z up): the default of every stage that needs
#: it (automatic placement, recovery's turns, the floor); `AutoInitConfig(up_world=None)` derives it
#: from the cameras instead.
WORLD_UP = (0.0, 0.0, 1.0)
