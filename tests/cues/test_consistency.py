import cv2
import numpy as np
import pytest

from skintrack.cues.consistency import ConsistencyConfig, consistent_masks
from skintrack.errors import InputError
from skintrack.evaluate.silhouette import iou
from skintrack.track.views import render_views
from tests.track.conftest import builtin_model, cameras, world_from_model  # noqa: F401  (fixtures)


def _scene(builtin_model, cameras, world_from_model):  # noqa: F811
    theta = np.zeros(builtin_model.n_dofs)
    masks = [v.mask() for v in render_views(builtin_model, theta, world_from_model, cameras)]
    joints = builtin_model.pose(theta).joints @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    return masks, (joints.min(axis=0) - 0.15, joints.max(axis=0) + 0.15)


def test_a_region_only_one_camera_sees_is_dropped(builtin_model, cameras, world_from_model):  # noqa: F811
    masks, box = _scene(builtin_model, cameras, world_from_model)
    shadow = masks[0].copy()
    ys, xs = np.nonzero(masks[0])
    height = ys.max() - ys.min()
    centre = (int(xs.max() + 0.08 * height), int(ys.min() + 0.6 * height))
    blob = np.zeros(masks[0].shape, np.uint8)
    cv2.ellipse(blob, centre, (int(0.12 * height), int(0.35 * height)), 0, 0, 360, 1, -1)
    shadow |= blob.astype(bool)
    assert (shadow & ~masks[0]).sum() > 0.2 * masks[0].sum()  # a big, attached spurious region
    out = consistent_masks(cameras, [shadow] + masks[1:], box)
    cleaned = out[0] > 0
    # Most of it goes; what stays lies inside the other cameras' hull next to the subject.
    assert (cleaned & ~masks[0]).sum() < 0.4 * (shadow & ~masks[0]).sum()
    assert (masks[0] & ~cleaned).sum() < 0.005 * masks[0].sum()  # the subject itself is kept
    for o, m in zip(out[1:], masks[1:]):
        assert iou(m, o > 0) > 0.995  # the other cameras' silhouettes stay as they were
    assert out[1].dtype == np.uint8 and set(np.unique(out[1])) <= {0, 255}


def test_one_camera_or_empty_hull_leaves_masks(builtin_model, cameras, world_from_model):  # noqa: F811
    masks, box = _scene(builtin_model, cameras, world_from_model)
    single = consistent_masks(cameras[:1], masks[:1], box)
    np.testing.assert_array_equal(single[0] > 0, masks[0])
    far = (box[0] + 50.0, box[1] + 50.0)  # a box nowhere near the subject: no common volume
    for o, m in zip(consistent_masks(cameras, masks, far), masks):
        np.testing.assert_array_equal(o > 0, m)
    with pytest.raises(InputError):
        consistent_masks(cameras, masks[:2], box)
    with pytest.raises(InputError):
        ConsistencyConfig(coarse_voxel_m=0.0)


def test_the_trackers_border_leaves_out_the_cut(builtin_model, cameras, world_from_model):  # noqa: F811
    """Where the check cuts a camera's silhouette, the new outline is the hull's: no border point there."""
    from skintrack.cues.border import BorderMap
    from skintrack.cues.extract import CameraCues, FrameCues
    from skintrack.track.tracker import TrackConfig, _consistent

    masks, box = _scene(builtin_model, cameras, world_from_model)
    ys, xs = np.nonzero(masks[0])
    height = ys.max() - ys.min()
    blob = np.zeros(masks[0].shape, np.uint8)
    cv2.ellipse(blob, (int(xs.max() + 0.08 * height), int(ys.min() + 0.6 * height)),
                (int(0.12 * height), int(0.35 * height)), 0, 0, 360, 1, -1)
    observed = [np.where(masks[0] | blob.astype(bool), 255, 0).astype(np.uint8)]
    observed += [np.where(m, 255, 0).astype(np.uint8) for m in masks[1:]]
    cues = FrameCues(0, tuple(CameraCues(m, BorderMap.from_mask(m), None) for m in observed))
    out = _consistent(cues, cameras, box, TrackConfig(consistent_silhouettes=True))
    cut = (observed[0] > 0) & (out.cameras[0].mask == 0)
    assert cut.sum() > 0.1 * masks[0].sum()
    plain = BorderMap.from_mask(out.cameras[0].mask)
    # Pixels with a 4-neighbour that was cut away (a border pixel is one with a 4-neighbour outside).
    near_cut = cv2.dilate(cut.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))).astype(bool)
    u, v = out.cameras[0].border.points.T.astype(int)
    assert not np.any(near_cut[v, u])  # none on the cut
    pu, pv = plain.points.T.astype(int)
    assert np.any(near_cut[pv, pu])  # where the plain border of the cut mask has some
    assert out.cameras[0].border.n_points > 0.5 * plain.n_points
    assert all(o is c for o, c in zip(out.cameras[1:], cues.cameras[1:]) if np.array_equal(o.mask, c.mask))
