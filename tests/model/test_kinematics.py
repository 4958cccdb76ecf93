import numpy as np

from skintrack.geometry import so3
from skintrack.model.kinematics import compose_chains


def test_compose_chains_is_the_product_along_each_chain(rng):
    """model_from_bone[b] = local[root] @ ... @ local[b] for a branching tree, over a batch of poses."""
    parents = np.array([-1, 0, 1, 1, 0, 4, -1, 6])
    R = so3.exp(rng.normal(size=(3, len(parents), 3)))
    t = rng.normal(size=(3, len(parents), 3))
    out = compose_chains(R, t, parents)
    assert out.shape == (3, len(parents), 4, 4)
    for f in range(3):
        for b in range(len(parents)):
            want, k = np.eye(4), b
            while k >= 0:
                local = np.eye(4)
                local[:3, :3], local[:3, 3] = R[f, k], t[f, k]
                want, k = local @ want, parents[k]
            assert np.allclose(out[f, b], want, rtol=0, atol=1e-12)
    assert np.allclose(compose_chains(R[0], t[0], parents), out[0])
