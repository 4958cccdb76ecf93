# skintrack DoF spec: the built-in procedural subject (skintrack/model/builtin.py), 46 degrees of freedom.
# Format: see skintrack/model/spec.py. Angles in DEGREES, translations in METRES, axes in the MODEL frame
# at rest (+x = subject's left, +y = up, +z = forward; A-pose with straight arms 45 deg down, root joint at
# the origin). The rig has exactly these 22 bones, with the Anny rig's names, so nothing is merged.
#
# 22 tracked bones, 46 DoF (Ballan & Cortelazzo 2008): pelvis/root 6, spine 3+3+1, head/neck 3,
# clavicles 2+2, upper arms 3+3, forearms 1+1, hands 2+2, thighs 3+3, calves 1+1, feet 2+2, toes 1+1.
# `head` is tracked with no DoF: it rides rigidly on neck01 but keeps its own joint (for joint errors).
#
# The axes follow the rules of anny_46dof.yaml, computed from the built-in subject's rest joints
# (skintrack/model/_builtin_shape.py, joint_positions; d = unit direction of a bone segment, rounded to
# 4 decimals; "move(d, t)" = unit(d x t_perp), a positive rotation about it swings d towards t):
#   * elbow flex = move(d_forearm, +z): the arm is straight at rest, so the hinge is the one that brings
#     the wrist forwards; limits 0..145 (no hyperextension).
#   * knee flex = unit(d_thigh x d_shank) (the knee rests bent 4 deg): + takes the ankle backwards;
#     the lower limit -4 straightens it.
#   * upperarm01, upperleg01: flex = move(d, +z) (swing forward), abd = flex x d (+ swings the limb
#     outwards), twist = +d (+ is internal rotation): orthonormal, a full exponential map.
#   * clavicle: elev = move(d_clavicle, +y) (shrug), protr = move(d_clavicle, +z) (shoulder forward).
#   * wrist (hand h = wrist -> hand tip; the palm faces the thigh, p = unit(h x +z); the thumb is at +z):
#     flex = move(h, p) (palmar flexion +), dev = move(h, +z) (radial deviation +).
#   * foot (f = ankle -> ball of the foot): dorsi = move(f, +y) (toes up +), inv = -f (+ turns the sole
#     medially). toe (toe1-1 -> toe tip): dorsi = move(t, +y).
#   * trunk and neck: flex = +x (bend forward), lbend = -z (bend towards the subject's left),
#     twist = +y (turn towards the subject's left).
# Right-side axes are the mirror images (x -> -x) of the left ones, as pseudo-vectors: (ax, -ay, -az).
# Limits: the anatomical ranges of anny_46dof.yaml, relative to this rest pose (arms rest 45 deg abducted,
# so shoulder abduction runs -75..135).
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
    - {name: flex, kind: rot, axis: x, limits: [-25, 45]}
    - {name: lbend, kind: rot, axis: -z, limits: [-25, 25]}
    - {name: twist, kind: rot, axis: y, limits: [-25, 25]}
  spine03:
    - {name: flex, kind: rot, axis: x, limits: [-25, 45]}
    - {name: lbend, kind: rot, axis: -z, limits: [-25, 25]}
    - {name: twist, kind: rot, axis: y, limits: [-30, 30]}
  spine01:
    - {name: flex, kind: rot, axis: x, limits: [-20, 30]}
  neck01:
    - {name: flex, kind: rot, axis: x, limits: [-50, 60]}
    - {name: lbend, kind: rot, axis: -z, limits: [-40, 40]}
    - {name: twist, kind: rot, axis: y, limits: [-70, 70]}
  head: []
  clavicle.L:
    - {name: elev, kind: rot, axis: [0.2316, 0.0000, 0.9728], limits: [-10, 40]}
    - {name: protr, kind: rot, axis: [-0.1546, -0.9880, 0.0000], limits: [-25, 25]}
  clavicle.R:
    - {name: elev, kind: rot, axis: [0.2316, 0.0000, -0.9728], limits: [-10, 40]}
    - {name: protr, kind: rot, axis: [-0.1546, 0.9880, 0.0000], limits: [-25, 25]}
  upperarm01.L:
    - {name: flex, kind: rot, axis: [-0.7071, -0.7071, 0.0000], limits: [-60, 170]}
    - {name: abd, kind: rot, axis: [0.0000, 0.0000, 1.0000], limits: [-75, 135]}
    - {name: twist, kind: rot, axis: [0.7071, -0.7071, 0.0000], limits: [-90, 90]}
  upperarm01.R:
    - {name: flex, kind: rot, axis: [-0.7071, 0.7071, 0.0000], limits: [-60, 170]}
    - {name: abd, kind: rot, axis: [0.0000, 0.0000, -1.0000], limits: [-75, 135]}
    - {name: twist, kind: rot, axis: [0.7071, 0.7071, 0.0000], limits: [-90, 90]}
  lowerarm01.L:
    - {name: flex, kind: rot, axis: [-0.7071, -0.7071, 0.0000], limits: [0, 145]}
  lowerarm01.R:
    - {name: flex, kind: rot, axis: [-0.7071, 0.7071, 0.0000], limits: [0, 145]}
  wrist.L:
    - {name: flex, kind: rot, axis: [0.0000, 0.0000, -1.0000], limits: [-70, 80]}
    - {name: dev, kind: rot, axis: [-0.7071, -0.7071, 0.0000], limits: [-30, 20]}
  wrist.R:
    - {name: flex, kind: rot, axis: [0.0000, 0.0000, 1.0000], limits: [-70, 80]}
    - {name: dev, kind: rot, axis: [-0.7071, 0.7071, 0.0000], limits: [-30, 20]}
  upperleg01.L:
    - {name: flex, kind: rot, axis: [-0.9996, -0.0282, 0.0000], limits: [-30, 125]}
    - {name: abd, kind: rot, axis: [-0.0007, 0.0256, 0.9997], limits: [-35, 45]}
    - {name: twist, kind: rot, axis: [0.0282, -0.9993, 0.0256], limits: [-45, 45]}
  upperleg01.R:
    - {name: flex, kind: rot, axis: [-0.9996, 0.0282, 0.0000], limits: [-30, 125]}
    - {name: abd, kind: rot, axis: [-0.0007, -0.0256, -0.9997], limits: [-35, 45]}
    - {name: twist, kind: rot, axis: [0.0282, 0.9993, -0.0256], limits: [-45, 45]}
  lowerleg01.L:
    - {name: flex, kind: rot, axis: [0.9962, 0.0260, -0.0837], limits: [-4, 145]}
  lowerleg01.R:
    - {name: flex, kind: rot, axis: [0.9962, -0.0260, 0.0837], limits: [-4, 145]}
  foot.L:
    - {name: dorsi, kind: rot, axis: [-0.9985, 0.0000, 0.0551], limits: [-50, 25]}
    - {name: inv, kind: rot, axis: [-0.0519, 0.3371, -0.9400], limits: [-25, 35]}
  foot.R:
    - {name: dorsi, kind: rot, axis: [-0.9985, 0.0000, -0.0551], limits: [-50, 25]}
    - {name: inv, kind: rot, axis: [-0.0519, -0.3371, 0.9400], limits: [-25, 35]}
  toe1-1.L:
    - {name: dorsi, kind: rot, axis: [-0.9981, 0.0000, 0.0614], limits: [-40, 60]}
  toe1-1.R:
    - {name: dorsi, kind: rot, axis: [-0.9981, 0.0000, -0.0614], limits: [-40, 60]}
