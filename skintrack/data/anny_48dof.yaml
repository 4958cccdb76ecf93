# skintrack DoF spec: the Anny / MakeHuman rig (104 bones) reduced to 48 degrees of freedom (`--rig anny_48dof`;
# the default until 2026-12-25, when anny_59dof.yaml took its place).
# It is the paper's 46-DoF reduction (anny_46dof.yaml, `--rig anny_46dof`; its header, kept below, says
# how every axis and limit was chosen) with one more DoF per foot: `rot`, a turn of the foot about the
# leg's long axis.
#
# Why. The paper's foot has two DoF (dorsiflexion, inversion), so the direction the toes point in,
# seen from above, is fixed to the shank: a foot could only turn in or out with the whole leg, through the
# thigh's twist, which also turns the knee's hinge plane. A real foot turns against the shank by tens of
# degrees (the tibia's axial rotation, 30-40 deg with the knee bent, plus the subtalar joint's
# abduction and adduction). Fitted directly to the joints of motion-capture clips posed on the full
# 104-bone rig (the shared sample takes' ground truth; no image involved), the paper's reduction cannot
# follow the feet: best fit over the clip frames of walk_131_01 5.2 mm (toes 12-13 mm, knees 7-10 mm),
# hop_131_03 4.4 mm; with `rot` 2.6 and 1.9 mm (docs/tracking.md).
#
#   * foot rot: axis = the shank's direction at rest (lowerleg01 -> foot, the neutral Anny: left
#     (0.1033, -0.9905, -0.0902)); + turns the toes medially (internal rotation) on both sides, the
#     right axis the mirror pseudo-vector as everywhere below. Limits -40..30 deg (external..internal:
#     the tibia's axial range with the knee bent, as anatomy texts give it).
#
# ---- the paper's reduction (anny_46dof.yaml), whose axes and limits this spec keeps ----
# skintrack DoF spec: the Anny / MakeHuman rig (104 bones) reduced to the paper's 46 degrees of freedom.
# Format: see skintrack/model/spec.py. Angles in DEGREES, translations in METRES, axes in the MODEL frame
# at rest (Anny: +x = subject's left, +y = up, +z = forward; A-pose, origin near the pelvis).
#
# 22 tracked bones, 46 DoF (Ballan & Cortelazzo 2008): pelvis/root 6, spine 3+3+1, head/neck 3,
# clavicles 2+2, upper arms 3+3, forearms 1+1, hands 2+2, thighs 3+3, calves 1+1, feet 2+2, toes 1+1.
# `head` is tracked with no DoF: it rides rigidly on neck01 but keeps its own joint (for joint errors).
#
# How the axes were chosen. Every limb axis was computed from the neutral Anny rig's rest joint positions
# (joint = bone head), d = unit direction of a bone segment, then rounded to 4 decimals:
#   * "move(d, t)" = unit(d x t_perp) with t_perp = t minus its component along d: a positive rotation
#     about it swings d towards t.
#   * hinges: elbow flex = unit(d_upperarm x d_forearm), knee flex = unit(d_thigh x d_shank). Both joints
#     are slightly bent at rest (elbow 43 deg, knee 10 deg), so this is the normal of the plane in which
#     they bend and a positive angle bends them further: the knee takes the ankle backwards (-z) and up,
#     the elbow brings the wrist forwards/up (checked numerically in tests/model/test_body.py).
#     Lower limits undo the rest bend exactly (straight limb, no hyperextension).
#   * 3-DoF limbs (upperarm01, upperleg01): flex = move(d, +z) (swing forward), abd = the third
#     orthonormal axis, signed so that + swings the limb outwards (laterally), twist = +-d, signed so that
#     + is internal rotation. The three are orthonormal: a full exponential map.
#   * clavicle: elev = move(d_clavicle, +y) (shrug), protr = move(d_clavicle, +z) (shoulder forward).
#   * wrist (hand direction h = wrist -> middle finger base; radial side r = little -> index finger base;
#     palm normal p = the side the fingers curl towards): flex = move(h, p) (palmar flexion +),
#     dev = move(h, r) (radial deviation +).
#   * foot (f = ankle -> middle toe base): dorsi = move(f, +y) (toes up +), inv = +-f signed so that +
#     turns the sole medially (inversion). toe (t = big toe, toe1-1 -> toe1-2): dorsi = move(t, +y).
#   * trunk and neck: flex = +x (bend forward), lbend = -z (bend towards the subject's left),
#     twist = +y (turn towards the subject's left).
# Right-side axes are the mirror images (x -> -x) of the left ones, as pseudo-vectors: (ax, -ay, -az).
#
# How the limits were chosen: common anatomical ranges of motion, expressed relative to the A-pose rest
# (e.g. the arm rests 42 deg abducted, so shoulder abduction runs -75..140 rather than -30..180).
# The limits bound each exp-map component separately. Root rotation: +-200 deg per component, so a turn
# through 180 deg about a principal axis does not stop at the bound, while |omega| <= 200 deg * sqrt(3)
# = 6.05 rad stays below 2 pi, where the exp map's Jacobian becomes singular. Root translation +-10 m.
# Trunk and neck (spine05, spine03, spine01, neck01): +-80 deg per component. Each of these bones stands
# for two or three of the rig's (spine04, spine02, neck02-03 are merged into them), and the anatomical
# ranges first used here (flex -25..45, bend and twist +-25, neck flex -50..60) were too tight for the
# shared sample takes of the independent generator: tracking the walk_131_01 take hunched the model
# against them (spine01 flex at its bound in 96 % of the frames, MPJPE 22.1 mm, PDE 10.3 %); with +-80
# it tracks at 10.4 mm, 6.9 % (spine01 flex about 67 deg, neck01 flex -80), the cartwheel_49_08 take at
# 23.9 mm against 40.5. The benchmark's takes (rendered within the old ranges) track the same (PDE within
# 0.2 points), with two cameras better (60.1 against 67.1 mm summed over the 8 clips); worse: a model of
# another subject tracked without --fit-shape (230.5 against 186.0 mm; on takes rendered within these
# limits, with the recovery's last-frame start, 184.7: docs/history/benchmark-2026-12.md).
#
# Merging: every untracked bone goes into its nearest tracked ancestor (pelvis.L/R -> root; spine04 ->
# spine05; spine02 -> spine03; neck02, neck03 -> neck01; eyes -> head; shoulder01 -> clavicle; the twist
# bones upperarm02 -> upperarm01, lowerarm02 -> lowerarm01, upperleg02 -> upperleg01, lowerleg02 ->
# lowerleg01; metacarpals and fingers -> wrist; toe1-2 -> toe1-1), except the rule below: the other toe
# chains (children of foot) join the big toe's bone, so all toes bend together.
format: 1
up: +y
tracked:
  root:
    - {name: tx, kind: trans, axis: x, limits: [-10, 10]}
    - {name: ty, kind: trans, axis: y, limits: [-10, 10]}
    - {name: tz, kind: trans, axis: z, limits: [-10, 10]}
    - {name: rx, kind: rot, axis: x, limits: [-200, 200]}
    - {name: ry, kind: rot, axis: y, limits: [-200, 200]}
    - {name: rz, kind: rot, axis: z, limits: [-200, 200]}
  spine05:
    - {name: flex, kind: rot, axis: x, limits: [-80, 80]}
    - {name: lbend, kind: rot, axis: -z, limits: [-80, 80]}
    - {name: twist, kind: rot, axis: y, limits: [-80, 80]}
  spine03:
    - {name: flex, kind: rot, axis: x, limits: [-80, 80]}
    - {name: lbend, kind: rot, axis: -z, limits: [-80, 80]}
    - {name: twist, kind: rot, axis: y, limits: [-80, 80]}
  spine01:
    - {name: flex, kind: rot, axis: x, limits: [-80, 80]}
  neck01:
    - {name: flex, kind: rot, axis: x, limits: [-80, 80]}
    - {name: lbend, kind: rot, axis: -z, limits: [-80, 80]}
    - {name: twist, kind: rot, axis: y, limits: [-80, 80]}
  head: []
  clavicle.L:
    - {name: elev, kind: rot, axis: [-0.0233, 0.0000, 0.9997], limits: [-10, 40]}
    - {name: protr, kind: rot, axis: [0.2170, -0.9762, 0.0000], limits: [-25, 25]}
  clavicle.R:
    - {name: elev, kind: rot, axis: [-0.0233, 0.0000, -0.9997], limits: [-10, 40]}
    - {name: protr, kind: rot, axis: [0.2170, 0.9762, 0.0000], limits: [-25, 25]}
  upperarm01.L:
    - {name: flex, kind: rot, axis: [-0.7469, -0.6649, 0.0000], limits: [-60, 170]}
    - {name: abd, kind: rot, axis: [-0.0108, 0.0121, 0.9999], limits: [-75, 140]}
    - {name: twist, kind: rot, axis: [0.6648, -0.7468, 0.0162], limits: [-90, 90]}
  upperarm01.R:
    - {name: flex, kind: rot, axis: [-0.7469, 0.6649, 0.0000], limits: [-60, 170]}
    - {name: abd, kind: rot, axis: [-0.0108, -0.0121, -0.9999], limits: [-75, 140]}
    - {name: twist, kind: rot, axis: [0.6648, 0.7468, -0.0162], limits: [-90, 90]}
  lowerarm01.L:
    - {name: flex, kind: rot, axis: [-0.7460, -0.6627, 0.0657], limits: [-43, 105]}
  lowerarm01.R:
    - {name: flex, kind: rot, axis: [-0.7460, 0.6627, -0.0657], limits: [-43, 105]}
  wrist.L:
    - {name: flex, kind: rot, axis: [0.5051, -0.5701, -0.6479], limits: [-70, 80]}
    - {name: dev, kind: rot, axis: [-0.7535, -0.6573, -0.0091], limits: [-30, 20]}
  wrist.R:
    - {name: flex, kind: rot, axis: [0.5051, 0.5701, 0.6479], limits: [-70, 80]}
    - {name: dev, kind: rot, axis: [-0.7535, 0.6573, 0.0091], limits: [-30, 20]}
  upperleg01.L:
    - {name: flex, kind: rot, axis: [-0.9964, -0.0848, 0.0000], limits: [-30, 125]}
    - {name: abd, kind: rot, axis: [-0.0070, 0.0820, 0.9966], limits: [-35, 45]}
    - {name: twist, kind: rot, axis: [0.0846, -0.9930, 0.0823], limits: [-45, 45]}
  upperleg01.R:
    - {name: flex, kind: rot, axis: [-0.9964, 0.0848, 0.0000], limits: [-30, 125]}
    - {name: abd, kind: rot, axis: [-0.0070, -0.0820, -0.9966], limits: [-35, 45]}
    - {name: twist, kind: rot, axis: [0.0846, 0.9930, -0.0823], limits: [-45, 45]}
  lowerleg01.L:
    - {name: flex, kind: rot, axis: [0.9897, 0.0933, 0.1089], limits: [-10, 140]}
  lowerleg01.R:
    - {name: flex, kind: rot, axis: [0.9897, -0.0933, -0.1089], limits: [-10, 140]}
  foot.L:
    - {name: dorsi, kind: rot, axis: [-0.9950, 0.0000, 0.1001], limits: [-50, 25]}
    - {name: inv, kind: rot, axis: [-0.0947, 0.3260, -0.9406], limits: [-25, 35]}
    - {name: rot, kind: rot, axis: [0.1033, -0.9905, -0.0902], limits: [-40, 30]}
  foot.R:
    - {name: dorsi, kind: rot, axis: [-0.9950, 0.0000, -0.1001], limits: [-50, 25]}
    - {name: inv, kind: rot, axis: [-0.0947, -0.3260, 0.9406], limits: [-25, 35]}
    - {name: rot, kind: rot, axis: [0.1033, 0.9905, 0.0902], limits: [-40, 30]}
  toe1-1.L:
    - {name: dorsi, kind: rot, axis: [-0.9962, 0.0000, 0.0871], limits: [-40, 60]}
  toe1-1.R:
    - {name: dorsi, kind: rot, axis: [-0.9962, 0.0000, -0.0871], limits: [-40, 60]}
merge:
  - {bones: ["toe2-*.L", "toe3-*.L", "toe4-*.L", "toe5-*.L"], into: toe1-1.L}
  - {bones: ["toe2-*.R", "toe3-*.R", "toe4-*.R", "toe5-*.R"], into: toe1-1.R}
