"""Rig reduction: keep exactly the spec's tracked bones, merging every other bone's skin weights.

Each untracked bone merges into a tracked bone (the first matching merge rule of the spec, else its
nearest tracked ancestor); its skin weights are summed into that bone's, duplicate influences of a
vertex combined. The reduced rig keeps the tracked bones' rest frames, so at zero pose it reproduces
the rest mesh exactly; each tracked bone's parent becomes its nearest tracked ancestor.
"""

from __future__ import annotations

import difflib
from dataclasses import replace

import numpy as np

from skintrack.errors import InputError
from skintrack.model.rig import Rig
from skintrack.model.spec import DofSpec


def check_spec_against_rig(rig: Rig, spec: DofSpec) -> None:
    """Raise InputError (naming the spec file) if the spec names bones the rig lacks or rules match nothing."""
    names = set(rig.bone_names)
    for b in spec.tracked_bones:
        if b not in names:
            close = difflib.get_close_matches(b, rig.bone_names, n=3, cutoff=0.5)
            hint = f"; closest: {', '.join(close)}" if close else ""
            raise InputError(f"tracked bone '{b}' is not in the rig ({rig.source or 'rig'}){hint}", spec.source)
    for m in spec.merges:
        if not any(m.matches(n) for n in rig.bone_names):
            close = difflib.get_close_matches(m.patterns[0], rig.bone_names, n=3, cutoff=0.5)
            hint = f"; closest: {', '.join(close)}" if close else ""
            raise InputError(f"merge rule {list(m.patterns)} matches no bone of the rig{hint}", spec.source)


def merge_targets(rig: Rig, spec: DofSpec) -> np.ndarray:
    """(B_rig,) int64: for each rig bone, the rig index of the tracked bone it maps to (itself if tracked)."""
    check_spec_against_rig(rig, spec)
    tracked = set(spec.tracked_bones)
    target = np.full(rig.n_bones, -1, dtype=np.int64)
    for b, name in enumerate(rig.bone_names):
        if name in tracked:
            target[b] = b
            continue
        rule = next((m for m in spec.merges if m.matches(name)), None)
        if rule is not None:
            target[b] = rig.bone_index(rule.into)
            continue
        a = int(rig.parents[b])
        while a >= 0 and rig.bone_names[a] not in tracked:
            a = int(rig.parents[a])
        if a < 0:
            raise InputError(
                f"rig bone '{name}' has no tracked ancestor and no merge rule: track its root or add a rule", spec.source
            )
        target[b] = a
    return target


def reduce_rig(rig: Rig, spec: DofSpec) -> tuple[Rig, tuple[tuple[str, str], ...]]:
    """Reduce `rig` to the spec's tracked bones.

    Returns:
        (reduced rig, merges): the reduced Rig has exactly the tracked bones, in the rig's topological
        order, with skin weights of merged bones summed into their targets (K not larger than before,
        rows summing to 1); merges is ((source_bone, target_bone), ...) for every untracked rig bone.
    """
    target = merge_targets(rig, spec)
    keep = np.flatnonzero(target == np.arange(rig.n_bones))
    new_index = np.full(rig.n_bones, -1, dtype=np.int64)
    new_index[keep] = np.arange(len(keep))
    parents = np.full(len(keep), -1, dtype=np.int64)
    for i, b in enumerate(keep):
        a = int(rig.parents[b])
        while a >= 0 and new_index[a] < 0:
            a = int(rig.parents[a])
        parents[i] = new_index[a] if a >= 0 else -1
    bones, weights = combine_influences(new_index[target[rig.skin_bones]], rig.skin_weights)
    merges = tuple((rig.bone_names[b], rig.bone_names[target[b]]) for b in range(rig.n_bones) if target[b] != b)
    reduced = replace(
        rig,
        bone_names=tuple(rig.bone_names[b] for b in keep),
        parents=parents,
        model_from_bone_rest=rig.model_from_bone_rest[keep].copy(),
        skin_bones=bones,
        skin_weights=weights,
    )
    return reduced, merges


def combine_influences(bones: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum duplicate bone influences per vertex.

    Args:
        bones: (V, K) int64 bone index per influence.
        weights: (V, K) float64 weights.
    Returns:
        (bones (V, K'), weights (V, K')): K' = most distinct bones of any vertex (with weight > 0);
        influences sorted by decreasing weight, padding with weight 0 on the vertex's first bone;
        rows renormalised to sum to 1.
    """
    V, K = bones.shape
    order = np.argsort(bones, axis=1, kind="stable")
    b = np.take_along_axis(bones, order, axis=1)
    w = np.take_along_axis(weights, order, axis=1)
    # Fold each run of equal bones into its first slot.
    start = np.ones((V, K), dtype=bool)
    start[:, 1:] = b[:, 1:] != b[:, :-1]
    run = np.cumsum(start, axis=1) - 1
    summed = np.zeros((V, K))
    np.add.at(summed, (np.repeat(np.arange(V), K), run.ravel()), w.ravel())
    run_bone = np.zeros((V, K), dtype=np.int64)
    run_bone[np.repeat(np.arange(V), K), run.ravel()] = b.ravel()
    idx = np.argsort(-summed, axis=1, kind="stable")
    summed = np.take_along_axis(summed, idx, axis=1)
    run_bone = np.take_along_axis(run_bone, idx, axis=1)
    k_new = max(int(np.max(np.sum(summed > 0, axis=1))), 1)
    summed, run_bone = summed[:, :k_new], run_bone[:, :k_new]
    run_bone = np.where(summed > 0, run_bone, run_bone[:, :1])
    summed = summed / summed.sum(axis=1, keepdims=True)
    return run_bone, summed
