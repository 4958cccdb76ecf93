"""Exports of a tracked motion: BVH, glTF 2.0 (.glb), CSV, TRC and C3D (see docs/exports.md).

`export_motion(out, fmt, path)` writes one format; `export_all(out_dir)` writes the defaults the
tracker leaves beside motion.npz (BVH and CSV).
"""

from __future__ import annotations

import logging
from pathlib import Path

from skintrack.errors import InputError
from skintrack.export.motion import Motion, read_motion
from skintrack.io_utils import prepare_output_file

log = logging.getLogger(__name__)

#: Formats and their default file names in the output directory.
FORMATS = {"bvh": "motion.bvh", "glb": "motion.glb", "csv": "joints.csv", "trc": "joints.trc", "c3d": "joints.c3d"}
#: Written by `export_all` (what `skintrack track` leaves by default).
DEFAULT_FORMATS = ("bvh", "csv")


def load_motion_model(motion: Motion):
    """The `BodyModel` a motion was tracked with (its `model` and `spec` entries, reshaped by its bone_scales)."""
    from skintrack.model.load import load_model

    model = load_model(motion.model, motion.spec or None)
    if motion.bone_scales is None:
        return model
    if motion.bone_scales.shape != (model.n_bones, 3):
        raise InputError(f"bone_scales are for {motion.bone_scales.shape[0]} bones, the model has {model.n_bones}",
                         motion.path)
    return model.reshaped(motion.bone_scales)


def export_motion(
    out: str | Path, fmt: str, path: str | Path | None = None, *, scale: float = 1.0, order: str = "ZYX",
    up: str = "z", motion: Motion | None = None, model=None, units: str = "mm", markers: str | None = None,
) -> Path:
    """Write one export of a tracker output.

    Args:
        out: the output directory (or its motion.npz).
        fmt: "bvh", "glb", "csv", "trc" or "c3d".
        path: the file to write; default the format's name in FORMATS, beside motion.npz.
        scale: BVH units per metre (1 metres, 100 centimetres).
        order: BVH rotation channel order.
        up: the world's up axis ("z" for skintrack's takes).
        units: TRC units, "mm" (default) or "m" (Pose2Sim's).
        markers: TRC marker names, "bones" (default) or "pose2sim" (`skintrack.export.markers`); TRC only
            (InputError with another format).
        motion, model: already loaded motion and `BodyModel`, to skip reading them again.

    Returns:
        The path written.
    """
    if fmt not in FORMATS:
        raise InputError(f"unknown export format {fmt!r} (choose from {', '.join(FORMATS)})")
    if markers is not None and fmt != "trc":
        raise InputError(f"marker names (--markers) apply to the trc format only, not {fmt}")
    motion = motion if motion is not None else read_motion(out)
    target = Path(path) if path is not None else motion.path.parent / FORMATS[fmt]
    prepare_output_file(target, f"{fmt} export")
    if fmt == "csv":
        from skintrack.export.tables import write_csv

        return write_csv(target, motion)
    if fmt == "trc":
        from skintrack.export.tables import write_trc

        return write_trc(target, motion, up, units, markers if markers is not None else "bones")
    if fmt == "c3d":
        from skintrack.export.c3d_export import write_c3d

        return write_c3d(target, motion)
    model = model if model is not None else load_motion_model(motion)
    if fmt == "bvh":
        from skintrack.export.bvh import write_bvh

        return write_bvh(target, model, motion, order=order, scale=scale, up=up)
    from skintrack.export.gltf import write_glb

    return write_glb(target, model, motion, up)


def export_all(out_dir: str | Path, formats: tuple[str, ...] = DEFAULT_FORMATS, model=None) -> tuple[Path, ...]:
    """Write `formats` (default BVH and CSV) beside `out_dir`/motion.npz; returns the paths written."""
    motion = read_motion(out_dir)
    if model is None and any(f in ("bvh", "glb") for f in formats):
        model = load_motion_model(motion)
    written = tuple(export_motion(out_dir, f, motion=motion, model=model) for f in formats)
    for p in written:
        log.info("wrote %s", p)
    return written
