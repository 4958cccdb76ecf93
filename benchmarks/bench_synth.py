"""Synthetic take speed: IK frames per second and rendered camera-frames per second (paper rig, full size).

Run: python benchmarks/bench_synth.py [MODEL.glb|builtin] [N_FRAMES]
Prints medians over frames. The render figure covers posing, normals, the supersampled subject box,
shading, compositing over the room, noise and H.264 encoding of each camera-frame.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from skintrack.model.load import load_model
from skintrack.synth import bvh, retarget
from skintrack.synth.background import render_room
from skintrack.synth.render import Appearance, finish, posed_surface, render_view
from skintrack.synth.rigs import paper_rig, room_for
from skintrack.synth.take_writer import place_in_room, timeline
from skintrack.synth.texture import body_texture
from skintrack.take.video import VideoWriter

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"


def main() -> None:
    model_arg = sys.argv[1] if len(sys.argv) > 1 else str(SHARED / "models" / "anny_neutral.glb")
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 12
    model = load_model(model_arg)
    motion = bvh.read_bvh(SHARED / "motions" / "cmu_131_01_walk.bvh")
    pose = bvh.resample_pose(bvh.forward_kinematics(motion), motion.fps, 0.5 + np.arange(n) / 21.0)
    targets = retarget.joint_targets(motion, pose, retarget.map_joints(motion, model), model)
    ik_times = []
    t_prev = time.perf_counter()
    retarget.solve_ik(model, targets, progress=lambda k: ik_times.append(time.perf_counter()))
    ik_dt = np.diff([t_prev] + ik_times)
    theta = timeline(retarget.solve_ik(model, targets).theta, 1, 0)
    cams = paper_rig()
    room = room_for(cams)
    t0 = time.perf_counter()
    backgrounds = [render_room(c, room) for c in cams]
    t_bg = (time.perf_counter() - t0) / len(cams)
    t0 = time.perf_counter()
    tex = body_texture(model.rig, 1024)
    t_tex = time.perf_counter() - t0
    app = Appearance(model.rig.triangles.astype(np.int64), model.rig.uvs, tex.image)
    M = place_in_room(model, theta, room.half_x, room.half_y)
    rng = np.random.default_rng(0)
    per_view = []
    with tempfile.TemporaryDirectory() as tmp:
        writers = [VideoWriter(Path(tmp) / f"{c.name}.mp4", 21.0).__enter__() for c in cams]
        for f in range(theta.shape[0]):
            t0 = time.perf_counter()
            verts, normals = posed_surface(model.pose(theta[f]).vertices, M, app.triangles)
            t_pose = time.perf_counter() - t0
            for c, cam in enumerate(cams):
                t1 = time.perf_counter()
                view = render_view(cam, backgrounds[c], verts, normals, app)
                writers[c].write(finish(view.image, 2.0, rng))
                per_view.append(time.perf_counter() - t1 + t_pose / len(cams))
        for w in writers:
            w.__exit__(None, None, None)
    print(f"model {model_arg}: {model.n_vertices} vertices, {len(model.rig.triangles)} triangles")
    print(f"IK: median {np.median(ik_dt) * 1000:.1f} ms/frame ({1.0 / np.median(ik_dt):.1f} frames/s)")
    print(f"room background: {t_bg:.2f} s per camera (once); texture: {t_tex:.2f} s (once)")
    print(f"render+encode: median {np.median(per_view) * 1000:.1f} ms per camera-frame "
          f"({1.0 / np.median(per_view):.1f} camera-frames/s), paper rig 1034x778, 2x supersampling")


if __name__ == "__main__":
    main()
