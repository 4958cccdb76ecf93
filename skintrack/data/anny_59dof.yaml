# skintrack DoF spec: the Anny / MakeHuman rig (104 bones) with its whole trunk and neck tracked, 59 DoF,
# the default since 2026-12-25 (docs/tracking.md, "The default rig"). anny_48dof.yaml (`--rig anny_48dof`)
# and the paper's reduction (anny_46dof.yaml) lump the five spine bones into three and the three neck
# bones into one, so a back that curls over five joints can only be followed by three.
#
# Everything is anny_48dof.yaml's (axes, limits, merges, the feet's turn; read its header and
# anny_46dof.yaml's for how they were chosen) except the trunk and neck: spine05, spine04, spine03, spine02,
# spine01, neck01 and neck02 each get flex (+x), lbend (-z) and twist (+y), +-60 deg per component (each
# bone now stands for itself alone; the 46-DoF spec's +-80 covers two or three bones). neck03 merges into
# neck02, pelvis.L/R into root. 25 tracked bones (the default's 22 plus spine04, spine02 and neck02),
# 59 DoF (48 - 10 + 21). Until 2026-12-22 this spec had the paper's feet (anny_57dof.yaml, 57 DoF).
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
    - {name: flex, kind: rot, axis: x, limits: [-60, 60]}
    - {name: lbend, kind: rot, axis: -z, limits: [-60, 60]}
    - {name: twist, kind: rot, axis: y, limits: [-60, 60]}
  spine04:
    - {name: flex, kind: rot, axis: x, limits: [-60, 60]}
    - {name: lbend, kind: rot, axis: -z, limits: [-60, 60]}
    - {name: twist, kind: rot, axis: y, limits: [-60, 60]}
  spine03:
    - {name: flex, kind: rot, axis: x, limits: [-60, 60]}
    - {name: lbend, kind: rot, axis: -z, limits: [-60, 60]}
    - {name: twist, kind: rot, axis: y, limits: [-60, 60]}
  spine02:
    - {name: flex, kind: rot, axis: x, limits: [-60, 60]}
    - {name: lbend, kind: rot, axis: -z, limits: [-60, 60]}
    - {name: twist, kind: rot, axis: y, limits: [-60, 60]}
  spine01:
    - {name: flex, kind: rot, axis: x, limits: [-60, 60]}
    - {name: lbend, kind: rot, axis: -z, limits: [-60, 60]}
    - {name: twist, kind: rot, axis: y, limits: [-60, 60]}
  neck01:
    - {name: flex, kind: rot, axis: x, limits: [-60, 60]}
    - {name: lbend, kind: rot, axis: -z, limits: [-60, 60]}
    - {name: twist, kind: rot, axis: y, limits: [-60, 60]}
  neck02:
    - {name: flex, kind: rot, axis: x, limits: [-60, 60]}
    - {name: lbend, kind: rot, axis: -z, limits: [-60, 60]}
    - {name: twist, kind: rot, axis: y, limits: [-60, 60]}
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
