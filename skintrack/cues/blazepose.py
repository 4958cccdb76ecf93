"""BlazePose (MediaPipe Pose "full"): 2D body landmarks and a person segmentation, without mediapipe.

Runs the two TFLite models in `skintrack/data/blazepose/` (Apache-2.0, see its README) with Google's
TFLite runtime (`ai-edge-litert`, the `person` extra), with MediaPipe's CPU pre- and post-processing
written out in numpy and OpenCV:

    pose_detection.tflite      input (1, 224, 224, 3) float32 RGB in [-1, 1], the image letterboxed
                               boxes (1, 2254, 12): box and 4 keypoints (x, y, w, h order, 224-px units)
                               scores (1, 2254, 1): logits
    pose_landmark_full.tflite  input (1, 256, 256, 3) float32 RGB in [0, 1], a rotated square crop
                               landmarks (1, 195): 39 x (x, y, z, visibility logit, presence logit), crop px
                               presence (1, 1): probability that a pose is in the crop
                               segmentation (1, 256, 256, 1): logits on the crop grid
                               heatmap (1, 64, 64, 39): logits, refine x, y
                               world (1, 117): unused

The constants follow MediaPipe v0.10.21's graphs (pose_detection_cpu, pose_landmark_by_roi_cpu,
tensors_to_pose_landmarks_and_segmentation, pose_detection_to_roi, pose_landmarks_to_roi,
pose_landmark_filtering) and the calculators they use. Checked against mediapipe 0.10.21 itself on
the shared real take (100 frames x 4 cameras): keypoints 0.7-1.7 px apart at the first frame and
about 2-3 px while tracking, masks IoU 0.95-0.996.

Conventions: images are (H, W, 3) uint8 BGR; image coordinates (u, v) in pixels with pixel centres at
integers (`skintrack.conventions`). A ROI is a rotated square `Roi(cu, cv, size, rotation)`: centre and
side in image pixels, `rotation` in radians turning the crop's x axis from image +u towards +v. Crop
coordinates (x, y) in [0, N] map to the image as p = c + size ((x/N - 0.5) e_x + (y/N - 0.5) e_y),
e_x = (cos r, sin r), e_y = (-sin r, cos r), crop pixel j sampled at x = j: MediaPipe's
ImageToTensorCalculator mapping, which the models were trained with (a half crop pixel off a strict
pixel-centre mapping; every output is decoded with the same map, so it cancels to first order).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from skintrack.errors import InputError

# ----------------------------------------------------------------- constants
DET_FILE = "pose_detection.tflite"
LMK_FILE = "pose_landmark_full.tflite"

DET_SIZE = 224                 # detector input (square)
DET_NUM_BOXES = 2254
DET_STRIDES = (8, 16, 32, 32, 32)
DET_SCORE_CLIP = 100.0         # TensorsToDetections score_clipping_thresh
DET_MIN_SCORE = 0.5            # min_score_thresh (= mediapipe min_detection_confidence)
DET_NMS_IOU = 0.3              # NonMaxSuppression min_suppression_threshold, WEIGHTED

LMK_SIZE = 256                 # landmark model input (square)
LMK_NUM = 39                   # 33 body landmarks + 2 alignment (33: hip centre, 34: scale/rotation) + 4 unused
LMK_HEATMAP_KERNEL = 7         # RefineLandmarksFromHeatmap kernel_size
LMK_HEATMAP_MIN_CONF = 0.5     # ... min_confidence_to_refine (proto default)
POSE_PRESENCE_MIN = 0.5        # ThresholdingCalculator (= mediapipe min_tracking_confidence)

ROI_SCALE = 1.25               # RectTransformation scale_x = scale_y, square_long
ROI_TARGET_ANGLE = math.pi / 2  # rotation_vector_target_angle_degrees: 90

#: The 33 body landmarks, in the model's order ("left" is the subject's left).
LANDMARK_NAMES = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel",
    "right_heel", "left_foot_index", "right_foot_index",
)
POSE_CONNECTIONS = (
    (0, 1), (1, 2), (2, 3), (3, 7), (0, 4), (4, 5), (5, 6), (6, 8), (9, 10), (11, 12),
    (11, 13), (13, 15), (15, 17), (15, 19), (15, 21), (17, 19), (12, 14), (14, 16), (16, 18),
    (16, 20), (16, 22), (18, 20), (11, 23), (12, 24), (23, 24), (23, 25), (24, 26), (25, 27),
    (26, 28), (27, 29), (28, 30), (29, 31), (30, 32), (27, 31), (28, 32),
)


class Roi(NamedTuple):
    """Rotated square region in image pixels (see module docstring)."""
    cu: float
    cv: float
    size: float
    rotation: float = 0.0


@dataclass(frozen=True, eq=False)
class Models:
    """Both interpreters (not thread-safe: one `Models` per thread) and the tensors' indices."""

    detector: object               # ai_edge_litert.interpreter.Interpreter
    landmarker: object
    anchors: np.ndarray            # (2254, 2) float32 anchor centres, normalised [0, 1] (w = h = 1)
    det_in: int                    # tensor indices, resolved by shape at load time
    det_boxes: int
    det_scores: int
    lmk_in: int
    lmk_landmarks: int
    lmk_presence: int
    lmk_seg: int
    lmk_heatmap: int


@dataclass(frozen=True, eq=False)
class PoseResult:
    """Output of :func:`run_landmarks`.

    landmarks: (39, 5) float32 -- u, v (image px), z (px, relative depth, same
        scale as u; hip-centre ~ 0, smaller = nearer), visibility, presence
        (both sigmoid probabilities).  Rows 0..32 are the body landmarks, rows 33
        and 34 the alignment points used by :func:`roi_from_keypoints`.
    pose_score: probability that a pose is in the ROI (tracking is lost if < 0.5).
    mask: (H, W) float32 in [0, 1], full-image person probability, 0 outside the ROI.
    """
    landmarks: np.ndarray
    pose_score: float
    mask: np.ndarray | None


# ----------------------------------------------------------------- loading
def ssd_anchors(input_size: int = DET_SIZE, strides=DET_STRIDES) -> np.ndarray:
    """Anchor centres as MediaPipe's SsdAnchorsCalculator for pose_detection.

    Options: num_layers 5, strides [8,16,32,32,32], anchor_offset 0.5,
    aspect_ratios [1.0], interpolated_scale_aspect_ratio 1.0 (proto default) ->
    2 anchors per cell per layer, consecutive layers with equal stride merged
    (so 6 per cell at stride 32), fixed_anchor_size -> w = h = 1.
    28*28*2 + 14*14*2 + 7*7*6 = 2254.  Returns (2254, 2) float32 (x, y) in [0, 1].
    """
    out = []
    layer = 0
    while layer < len(strides):
        last = layer
        n_per_cell = 0
        while last < len(strides) and strides[last] == strides[layer]:
            n_per_cell += 2      # one for aspect ratio 1.0, one interpolated-scale anchor
            last += 1
        fm = int(math.ceil(input_size / strides[layer]))
        ys, xs = np.mgrid[0:fm, 0:fm]
        c = np.stack([(xs + 0.5) / fm, (ys + 0.5) / fm], axis=-1).reshape(-1, 1, 2)
        out.append(np.repeat(c, n_per_cell, axis=1).reshape(-1, 2))
        layer = last
    return np.concatenate(out).astype(np.float32)


def _by_shape(details, shape, path) -> int:
    for d in details:
        if tuple(d["shape"]) == tuple(shape):
            return d["index"]
    raise InputError(f"not the expected BlazePose model: no tensor of shape {shape}", path)


def interpreter_class():
    """The TFLite interpreter class, or InputError naming the extra that installs it."""
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError:
        raise InputError("person silhouettes and keypoints need the TFLite runtime: "
                         "pip install 'skintrack[person]' (ai-edge-litert)") from None
    return Interpreter


def available() -> bool:
    """Whether the TFLite runtime is installed (`load` can work)."""
    try:
        interpreter_class()
    except InputError:
        return False
    return True


def load(model_dir=None, num_threads: int = 1) -> Models:
    """Load ``pose_detection.tflite`` and ``pose_landmark_full.tflite`` (default: the ones shipped).

    Args:
        model_dir: a folder holding both files, or None for `skintrack/data/blazepose`.
        num_threads: the interpreters' threads (1: the cameras run in threads of their own).
    """
    Interpreter = interpreter_class()
    folder = resources.files("skintrack") / "data" / "blazepose" if model_dir is None else Path(model_dir)
    paths = [str(folder / name) for name in (DET_FILE, LMK_FILE)]
    try:
        det = Interpreter(model_path=paths[0], num_threads=num_threads)
        lmk = Interpreter(model_path=paths[1], num_threads=num_threads)
    except (ValueError, RuntimeError, OSError) as e:
        raise InputError(f"cannot load the BlazePose models ({' '.join(str(e).split())[:200]})", paths[0]) from None
    det.allocate_tensors()
    lmk.allocate_tensors()
    dout, lout = det.get_output_details(), lmk.get_output_details()
    anchors = ssd_anchors()
    return Models(
        detector=det, landmarker=lmk, anchors=anchors,
        det_in=det.get_input_details()[0]["index"],
        det_boxes=_by_shape(dout, (1, DET_NUM_BOXES, 12), paths[0]),
        det_scores=_by_shape(dout, (1, DET_NUM_BOXES, 1), paths[0]),
        lmk_in=lmk.get_input_details()[0]["index"],
        lmk_landmarks=_by_shape(lout, (1, LMK_NUM * 5), paths[1]),
        lmk_presence=_by_shape(lout, (1, 1), paths[1]),
        lmk_seg=_by_shape(lout, (1, LMK_SIZE, LMK_SIZE, 1), paths[1]),
        lmk_heatmap=_by_shape(lout, (1, 64, 64, LMK_NUM), paths[1]),
    )


# ----------------------------------------------------------------- geometry
def roi_to_crop_matrix(roi: Roi, n: int) -> np.ndarray:
    """(2, 3) float64 affine A with crop_xy = A @ [u, v, 1] for an n x n crop of ``roi``."""
    c, s = math.cos(roi.rotation), math.sin(roi.rotation)
    k = n / roi.size
    r = np.array([[c, s], [-s, c]]) * k           # rows: e_x, e_y scaled
    t = n / 2.0 - r @ np.array([roi.cu, roi.cv])
    return np.hstack([r, t[:, None]])


def crop_to_image(a: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Map (..., 2) crop coordinates back to image pixels with the inverse of ``a``."""
    ainv = cv2.invertAffineTransform(a)
    return xy @ ainv[:, :2].T + ainv[:, 2]


def _crop(image_bgr: np.ndarray, a: np.ndarray, n: int, border: int) -> np.ndarray:
    """Bilinear n x n crop (uint8 RGB), as MediaPipe's warpPerspective + convertTo."""
    crop = cv2.warpAffine(image_bgr, a, (n, n), flags=cv2.INTER_LINEAR,
                          borderMode=border, borderValue=0)
    return cv2.cvtColor(crop, cv2.COLOR_BGR2RGB)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-np.clip(x, -80.0, 80.0)))


def _roi_from_alignment(p0, p1) -> Roi:
    """MediaPipe AlignmentPointsRects + RectTransformation(scale 1.25, square_long).

    p0: centre point (hip centre), p1: scale/rotation point, both image px.
    size = 2 * |p1 - p0| * 1.25; rotation makes p0 -> p1 point up in the crop.
    """
    (u0, v0), (u1, v1) = p0, p1
    size = 2.0 * math.hypot(u1 - u0, v1 - v0) * ROI_SCALE
    rot = ROI_TARGET_ANGLE - math.atan2(-(v1 - v0), u1 - u0)
    rot = rot - 2 * math.pi * math.floor((rot + math.pi) / (2 * math.pi))   # to [-pi, pi)
    return Roi(float(u0), float(v0), float(size), float(rot))


def roi_from_keypoints(kp: np.ndarray) -> Roi:
    """ROI for the next frame from this frame's landmarks.

    kp: (39, >=2) array from :func:`run_landmarks` (``PoseResult.landmarks``) in
    image px -- rows 33 (hip centre) and 34 (full-body scale/rotation point) are
    used, as MediaPipe's PoseLandmarksToRoi.  The 33-row output of
    :func:`landmarks_in_roi` is not enough: pass the 39-row array.
    """
    kp = np.asarray(kp)
    if kp.shape[0] < 35:
        raise InputError("roi_from_keypoints needs the 39 landmarks (rows 33 and 34)")
    return _roi_from_alignment(kp[33, :2], kp[34, :2])


def roi_from_box(u0: float, v0: float, u1: float, v1: float, margin: float = ROI_SCALE) -> Roi:
    """Upright square ROI around an axis-aligned person box [u0, u1] x [v0, v1] (px).

    side = margin * max(box width, box height), centred on the box.  margin
    1.25 matches MediaPipe's ROI scale (the ROI from alignment points is 1.25 x
    the diameter of the circle enclosing the person).
    """
    return Roi(0.5 * (u0 + u1), 0.5 * (v0 + v1), margin * max(u1 - u0, v1 - v0), 0.0)


# ----------------------------------------------------------------- landmarks
def _refine_from_heatmap(xy_norm: np.ndarray, heatmap: np.ndarray) -> np.ndarray:
    """RefineLandmarksFromHeatmapCalculator (kernel 7, min confidence 0.5).

    xy_norm: (39, 2) crop-normalised coordinates; heatmap: (64, 64, 39) logits.
    Each landmark is replaced by the sigmoid-weighted mean of the heatmap cell
    indices in a 7x7 window around int(x*64), int(y*64) (cell index j <-> x = j/64).
    """
    hh, hw, _ = heatmap.shape
    out = xy_norm.copy()
    off = (LMK_HEATMAP_KERNEL - 1) // 2
    for i in range(xy_norm.shape[0]):
        col, row = int(xy_norm[i, 0] * hw), int(xy_norm[i, 1] * hh)   # C++ truncation
        if not (0 <= col < hw and 0 <= row < hh):
            continue
        r0, r1 = max(0, row - off), min(hh, row + off + 1)
        c0, c1 = max(0, col - off), min(hw, col + off + 1)
        conf = _sigmoid(heatmap[r0:r1, c0:c1, i].astype(np.float64))
        ssum = conf.sum()
        if conf.max() >= LMK_HEATMAP_MIN_CONF and ssum > 0:
            # The window's cell indices broadcast (np.mgrid's arrays, without building them: most of
            # this function's time was np.mgrid).
            cc, rr = np.arange(c0, c1)[None, :], np.arange(r0, r1)[:, None]
            out[i, 0] = (cc * conf).sum() / hw / ssum
            out[i, 1] = (rr * conf).sum() / hh / ssum
    return out


def run_landmarks(models: Models, image_bgr: np.ndarray, roi: Roi,
                  with_mask: bool = True) -> PoseResult:
    """Run the landmark model on ``roi`` of ``image_bgr`` (H, W, 3) uint8 BGR."""
    h, w = image_bgr.shape[:2]
    n = LMK_SIZE
    a = roi_to_crop_matrix(roi, n)
    # ImageToTensor: bilinear, BORDER_REPLICATE (default), RGB, [0, 255] -> [0, 1].
    x = _crop(image_bgr, a, n, cv2.BORDER_REPLICATE).astype(np.float32) * (1.0 / 255.0)
    it = models.landmarker
    it.set_tensor(models.lmk_in, x[None])
    it.invoke()
    raw = it.get_tensor(models.lmk_landmarks).reshape(LMK_NUM, 5)
    pose_score = float(it.get_tensor(models.lmk_presence).reshape(()))
    heat = it.get_tensor(models.lmk_heatmap)[0]

    xy = _refine_from_heatmap(raw[:, :2] / n, heat) * n          # crop px
    lm = np.empty((LMK_NUM, 5), np.float32)
    lm[:, :2] = crop_to_image(a, xy.astype(np.float64))
    lm[:, 2] = raw[:, 2] * (roi.size / n)                        # z in image-px units
    lm[:, 3] = _sigmoid(raw[:, 3])
    lm[:, 4] = _sigmoid(raw[:, 4])

    mask = None
    if with_mask:
        seg = _sigmoid(it.get_tensor(models.lmk_seg)[0, :, :, 0])  # (256, 256) float32
        # WarpAffine(inverse matrix): bilinear, BORDER_ZERO -> 0 outside the ROI.
        mask = cv2.warpAffine(seg, a, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return PoseResult(lm, pose_score, mask)


def landmarks_in_roi(models: Models, image_bgr: np.ndarray, roi: Roi) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints (33, 3) float32 [u, v, visibility] in image px and mask (H, W) float32 in [0, 1].

    Thin wrapper over :func:`run_landmarks`; use that one when tracking (it
    keeps the alignment points and the pose score).
    """
    r = run_landmarks(models, image_bgr, roi)
    return r.landmarks[:33, [0, 1, 3]].copy(), r.mask


# ----------------------------------------------------------------- detector
@dataclass(frozen=True, eq=False)
class Detection:
    """One person detection: its score, box and the 4 keypoints that place the landmark model's ROI."""

    score: float
    box: np.ndarray        # (4,) u0, v0, u1, v1 image px
    keypoints: np.ndarray  # (4, 2) image px: hip centre, full-body point, shoulder centre, upper-body point


def detect_person(models: Models, image_bgr: np.ndarray,
                  min_score: float = DET_MIN_SCORE) -> Detection | None:
    """Best person detection on the whole (letterboxed) image, or None."""
    h, w = image_bgr.shape[:2]
    n = DET_SIZE
    # Whole image, padded to a square (keep_aspect_ratio, BORDER_ZERO); MediaPipe's
    # full-image rect has its centre at (W/2, H/2).
    a = roi_to_crop_matrix(Roi(w / 2.0, h / 2.0, float(max(w, h)), 0.0), n)
    x = _crop(image_bgr, a, n, cv2.BORDER_CONSTANT).astype(np.float32) * (2.0 / 255.0) - 1.0
    it = models.detector
    it.set_tensor(models.det_in, x[None])
    it.invoke()
    raw = it.get_tensor(models.det_boxes)[0]                      # (2254, 12)
    logit = it.get_tensor(models.det_scores)[0, :, 0]
    score = _sigmoid(np.clip(logit, -DET_SCORE_CLIP, DET_SCORE_CLIP))
    keep = np.flatnonzero(score >= min_score)
    if keep.size == 0:
        return None
    anc = models.anchors[keep]                                    # w = h = 1 (fixed size)
    r = raw[keep] / n                                             # x_scale = ... = 224
    ctr = r[:, 0:2] + anc
    half = 0.5 * r[:, 2:4]
    boxes = np.hstack([ctr - half, ctr + half])                   # (k, 4) x0 y0 x1 y1, normalised
    kps = r[:, 4:12].reshape(-1, 4, 2) + anc[:, None, :]
    sc = score[keep]
    # Weighted NMS, first (best) cluster only: all boxes with IoU > 0.3 to the top one.
    top = int(np.argmax(sc))
    b = boxes[top]
    ix = np.clip(np.minimum(boxes[:, 2], b[2]) - np.maximum(boxes[:, 0], b[0]), 0, None)
    iy = np.clip(np.minimum(boxes[:, 3], b[3]) - np.maximum(boxes[:, 1], b[1]), 0, None)
    inter = ix * iy
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    iou = inter / np.maximum(area + area[top] - inter, 1e-12)
    cl = iou > DET_NMS_IOU
    wgt = sc[cl] / sc[cl].sum()
    box = (boxes[cl] * wgt[:, None]).sum(0) * n
    kp = (kps[cl] * wgt[:, None, None]).sum(0) * n
    box_img = crop_to_image(a, box.reshape(2, 2).astype(np.float64)).reshape(4)
    kp_img = crop_to_image(a, kp.astype(np.float64))
    return Detection(float(sc[top]), box_img.astype(np.float32), kp_img.astype(np.float32))


def detect(models: Models, image_bgr: np.ndarray, min_score: float = DET_MIN_SCORE) -> Roi | None:
    """ROI for the landmark model from the best detection (PoseDetectionToRoi), or None."""
    d = detect_person(models, image_bgr, min_score)
    if d is None:
        return None
    return _roi_from_alignment(d.keypoints[0], d.keypoints[1])


# ----------------------------------------------------------------- tracking
class OneEuroFilter:
    """Vectorised one-euro filter, as mediapipe/util/filtering/one_euro_filter.cc.

    Filters an array of values (e.g. (2, 2) alignment points in px).  The speed
    used to adapt the cutoff is multiplied by ``value_scale`` (1 / object size),
    so ``beta`` acts on object-relative speed.
    """

    def __init__(self, min_cutoff: float, beta: float, d_cutoff: float = 1.0):
        self.min_cutoff, self.beta, self.d_cutoff = min_cutoff, beta, d_cutoff
        self.x_raw = self.x = self.dx = None

    @staticmethod
    def _alpha(cutoff, dt):
        tau = 1.0 / (2.0 * math.pi * cutoff)
        return 1.0 / (1.0 + tau / dt)

    def reset(self):
        self.x_raw = self.x = self.dx = None

    def __call__(self, value: np.ndarray, dt: float, value_scale: float = 1.0) -> np.ndarray:
        value = np.asarray(value, np.float64)
        if self.x is None:                       # first sample: pass through, derivative 0
            self.x_raw, self.x, self.dx = value, value, np.zeros_like(value)
            return value
        dvalue = (value - self.x_raw) * value_scale / dt
        ad = self._alpha(self.d_cutoff, dt)
        self.dx = ad * dvalue + (1.0 - ad) * self.dx
        a = self._alpha(self.min_cutoff + self.beta * np.abs(self.dx), dt)
        self.x = a * value + (1.0 - a) * self.x
        self.x_raw = value
        return self.x


# MediaPipe always smooths the two alignment points before building the next
# ROI (pose_landmark_filtering.pbtxt, independent of smooth_landmarks):
# one-euro, min_cutoff 0.01, beta 10, derivate_cutoff 1, value scale
# 1 / (2 |p34 - p33|).  Its Python API stamps frames 1/30 s apart.
AUX_MIN_CUTOFF, AUX_BETA, AUX_D_CUTOFF = 0.01, 10.0, 1.0


#: Length of `Tracker.state()`: has-ROI flag, the ROI (cu, cv, size, rotation), then the alignment points'
#: one-euro filter (has-state flag, x_raw, x, dx: (2, 2) each).
TRACKER_STATE_SIZE = 5 + 1 + 12


class Tracker:
    """Detect once, then follow the person with the previous frame's landmarks.

    Equivalent to ``mediapipe.solutions.pose.Pose(static_image_mode=False,
    smooth_landmarks=False, smooth_segmentation=False)``: the returned
    landmarks and mask are unsmoothed; only the alignment points that drive the
    next ROI are one-euro filtered (``smooth_roi=False`` disables this).
    ``dt`` is the frame interval the filter assumes (MediaPipe's Python API: 1/30 s).
    """

    def __init__(self, models: Models, dt: float = 1.0 / 30.0, smooth_roi: bool = True,
                 min_detection_score: float = DET_MIN_SCORE, min_pose_score: float = POSE_PRESENCE_MIN):
        self.models, self.dt, self.smooth_roi = models, dt, smooth_roi
        self.min_detection_score, self.min_pose_score = min_detection_score, min_pose_score
        self.roi: Roi | None = None
        self._aux = OneEuroFilter(AUX_MIN_CUTOFF, AUX_BETA, AUX_D_CUTOFF)

    def reset(self):
        self.roi = None
        self._aux.reset()

    def state(self) -> np.ndarray:
        """(TRACKER_STATE_SIZE,) float64 everything the next frame depends on (a checkpoint keeps it)."""
        out = np.zeros(TRACKER_STATE_SIZE)
        if self.roi is not None:
            out[0], out[1:5] = 1.0, tuple(self.roi)
        f = self._aux
        if f.x is not None:
            out[5] = 1.0
            out[6:18] = np.concatenate([np.reshape(f.x_raw, -1), np.reshape(f.x, -1), np.reshape(f.dx, -1)])
        return out

    def restore(self, state: np.ndarray) -> None:
        """Take up `state()` of an earlier tracker: the next frame is then followed as that one would."""
        state = np.asarray(state, dtype=np.float64).reshape(-1)
        if state.shape != (TRACKER_STATE_SIZE,) or not np.all(np.isfinite(state)):
            raise ValueError(f"a person tracker state is {TRACKER_STATE_SIZE} finite values, got {state.shape}")
        self.roi = Roi(*(float(v) for v in state[1:5])) if state[0] else None
        self._aux.reset()
        if state[5]:
            f = self._aux
            f.x_raw, f.x, f.dx = (state[6:10].reshape(2, 2).copy(), state[10:14].reshape(2, 2).copy(),
                                  state[14:18].reshape(2, 2).copy())

    def __call__(self, image_bgr: np.ndarray) -> PoseResult | None:
        roi = self.roi if self.roi is not None else detect(self.models, image_bgr, self.min_detection_score)
        if roi is None:
            self.reset()
            return None
        r = run_landmarks(self.models, image_bgr, roi)
        if r.pose_score < self.min_pose_score:
            self.reset()
            return None
        aux = r.landmarks[33:35, :2].astype(np.float64)
        if self.smooth_roi:
            scale = 2.0 * float(np.hypot(*(aux[1] - aux[0])))
            aux = self._aux(aux, self.dt, 1.0 / max(scale, 1e-6))
        self.roi = _roi_from_alignment(aux[0], aux[1])
        return r
