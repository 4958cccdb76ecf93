"""KLT endpoint error on a synthetic take against the ground-truth motion of the surface under each track.

    python benchmarks/bench_flow_accuracy.py TAKE MODEL [--frames N]

TAKE is a `skintrack synth` take (its gt.npz holds theta and world_from_model). For each frame t, the
KLT tracks from t-1 to t are attached to the exact surface point under their start on the model
rendered at the true theta(t-1) (the tracker's own attachment, `matching.flow_correspondences`);
that point is projected at the true theta(t); the endpoint error is its distance to the track's end.
Prints the distribution per camera and over all.
"""

from __future__ import annotations

import argparse

import numpy as np

from skintrack.cues.extract import CueConfig
from skintrack.cues.from_take import extractor_for_take
from skintrack.cues.silhouette import SilhouetteConfig
from skintrack.model.load import load_model
from skintrack.take.take import open_take
from skintrack.track.matching import FlowMatchConfig, flow_correspondences
from skintrack.track.residuals import model_points_and_jacobian
from skintrack.track.tracker import _valid
from skintrack.track.views import RenderMesh, render_views


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("take")
    ap.add_argument("model")
    ap.add_argument("--frames", type=int, default=60, help="frames to measure (default 60)")
    args = ap.parse_args()
    take = open_take(args.take)
    model = load_model(args.model)
    gt = np.load(f"{args.take}/gt.npz")
    W = gt["world_from_model"]
    mesh = RenderMesh.of_model(model)
    errors = [[] for _ in take.cameras]
    counts = [[] for _ in take.cameras]
    prev_views = None
    config = CueConfig(silhouette=SilhouetteConfig(method="chroma"))
    with extractor_for_take(take, config) as ex:
        for tf in take.frames(0, min(take.n_frames, args.frames + 1)):
            cues = ex.process(tf.index, tf.images, None)
            if prev_views is not None:
                tracks = [_valid(c.flow) for c in cues.cameras]
                corr = flow_correspondences(prev_views, tracks, FlowMatchConfig(edge_margin_px=0))
                pts, _ = model_points_and_jacobian(model, gt["theta"][tf.index], corr)
                world = pts @ W[:3, :3].T + W[:3, 3]
                for c, cam in enumerate(take.cameras):
                    sel = corr.camera_ids == c
                    err = np.linalg.norm(cam.project(world[sel]) - corr.targets_px[sel], axis=1)
                    errors[c].append(err)
                    counts[c].append(int(sel.sum()))
            prev_views = render_views(model, gt["theta"][tf.index], W, take.cameras, mesh=mesh)
    allerr = np.concatenate([np.concatenate(e) for e in errors])
    print(f"take {args.take}: {len(errors[0])} frame pairs, {allerr.size} tracks")
    for c, cam in enumerate(take.cameras):
        e = np.concatenate(errors[c])
        print(f"camera {cam.name}: tracks/frame {np.mean(counts[c]):6.1f}  endpoint error median {np.median(e):.3f} px"
              f"  p90 {np.quantile(e, 0.9):.3f}  p99 {np.quantile(e, 0.99):.3f}")
    print(f"all: median {np.median(allerr):.3f} px, p75 {np.quantile(allerr, 0.75):.3f}, p90 "
          f"{np.quantile(allerr, 0.9):.3f}, p99 {np.quantile(allerr, 0.99):.3f}, > 2 px {np.mean(allerr > 2) * 100:.1f}%")


if __name__ == "__main__":
    main()
