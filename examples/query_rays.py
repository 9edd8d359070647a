"""The ray-query API on its own: closest hits and occlusion for arbitrary rays.

    python examples/query_rays.py [OUT_DIR]

Casts random rays through the built-in room, checks a sample against brute force (every
triangle), and writes the hits to OUT_DIR/query_rays.npz.
"""
import time

import numpy as np

from vlfgl.bruteforce import cast_rays_bruteforce
from vlfgl.builtin import demo_scene

from _common import make_field, out_dir

out = out_dir()
scene, _, _ = demo_scene()
field = make_field(scene)

rng = np.random.default_rng(0)
n = 200_000
lo, hi = scene.bounds()
origins = rng.uniform(lo + 0.1, hi - 0.1, size=(n, 3))      # inside the room
directions = rng.normal(size=(n, 3))                         # any length; t is in these units

t0 = time.perf_counter()
hits = field.cast_rays(origins, directions)
t_cast = time.perf_counter() - t0
t0 = time.perf_counter()
blocked = field.occluded(origins, directions, t_max=0.5)     # anything within t <= 0.5?
t_occ = time.perf_counter() - t0

print(f"{n} rays: cast_rays {n / t_cast / 1e6:.2f} M rays/s, occluded {n / t_occ / 1e6:.2f} M rays/s")
print(f"hit fraction {np.isfinite(hits.t).mean():.3f} (a closed room: every ray should hit), "
      f"blocked within t=0.5: {blocked.mean():.3f}")
first = hits.mesh_id[0]
print(f"ray 0 hits mesh {first} ({scene.mesh(first).name!r}) triangle {hits.prim_id[0]} at t={hits.t[0]:.4f}, "
      f"barycentric uv {np.round(hits.uv[0], 4)}, normal {np.round(hits.normal[0], 4)}")

k = 2000
bf = cast_rays_bruteforce(scene, origins[:k], directions[:k])
assert np.allclose(hits.t[:k], bf.t, rtol=1e-9, atol=0), "field and brute force disagree"
assert np.array_equal(blocked[:k], bf.t <= 0.5)
print(f"the first {k} rays agree with brute force")
np.savez(out / "query_rays.npz", t=hits.t, mesh_id=hits.mesh_id, prim_id=hits.prim_id, uv=hits.uv,
         normal=hits.normal, occluded=blocked)
