"""A human-readable summary of a BodyModel (what `skintrack model info` prints)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from skintrack.model.body import BodyModel


def describe_model(model: BodyModel, source: str = "") -> str:
    """Multi-line text: tracked bones with their DoF and limits, DoF count and names, mesh size,
    subject height (rest extent along the up axis) and which rig bones were merged into which."""
    rig = model.rig
    lines = [f"model: {source or rig.source or '?'}"]
    lines.append(
        f"mesh: {rig.n_vertices} vertices, {len(rig.triangles)} triangles, "
        f"{'with' if rig.uvs is not None else 'no'} UVs, {rig.skin_bones.shape[1]} influences per vertex"
    )
    lines.append(f"subject height: {model.subject_height():.3f} m (rest extent along {_axis_name(model.up_axis)})")
    lines.append(f"tracked bones: {model.n_bones}; degrees of freedom: {model.n_dofs}")
    by_bone: dict[int, list[int]] = defaultdict(list)
    for j, d in enumerate(model.dofs):
        by_bone[d.bone].append(j)
    width = max(len(n) for n in model.bone_names)
    for b, name in enumerate(model.bone_names):
        parent = model.bone_names[model.parents[b]] if model.parents[b] >= 0 else "-"
        parts = []
        for j in by_bone[b]:
            d = model.dofs[j]
            short = d.name[len(name) + 1 :]
            if d.kind == "rot":
                parts.append(f"{short}[{np.degrees(d.lower):.0f},{np.degrees(d.upper):.0f} deg]")
            else:
                parts.append(f"{short}[{d.lower:g},{d.upper:g} m]")
        dofs = " ".join(parts) if parts else "(rigid on parent)"
        lines.append(f"  {name:<{width}}  parent {parent:<{width}}  {len(by_bone[b])} DoF: {dofs}")
    lines.append("DoF names: " + ", ".join(model.dof_names))
    merged: dict[str, list[str]] = defaultdict(list)
    for src, dst in model.merges:
        merged[dst].append(src)
    lines.append(f"merged bones: {len(model.merges)}")
    for dst in model.bone_names:
        if merged[dst]:
            lines.append(f"  {dst} <- {', '.join(merged[dst])}")
    return "\n".join(lines)


def _axis_name(axis: np.ndarray) -> str:
    for i, n in enumerate("xyz"):
        if abs(abs(axis[i]) - 1.0) < 1e-9:
            return ("+" if axis[i] > 0 else "-") + n
    return np.array2string(np.asarray(axis), precision=3)
