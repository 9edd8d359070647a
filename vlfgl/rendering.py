"""Images by ray tracing through a visibility field: Lambert + Blinn-Phong, hard shadows,
mirror reflections and ambient occlusion, vectorised over all pixels.

Every ray goes through the field (``field.cast_rays`` for closest hits, ``field.occluded`` for
shadow and AO rays), so an image is a direct picture of what the field answers.  Shading is done
in linear RGB and encoded to sRGB at the end.  Light units follow pyrender's (a directional
light's intensity is an irradiance, a point light's is divided by the squared distance, and the
diffuse term is albedo / pi), so the same lights give images of similar brightness in both.

Secondary rays start at the hit point pushed along the (viewer-facing) geometric normal by
``epsilon``, 1e-5 of the scene's bounding-box diagonal by default: large enough to clear the
surface they leave at any scene scale, small enough not to jump through thin walls.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field as dc_field

import numpy as np

from .camera import Camera, OrthographicCamera
from .colour import encode_srgb8, srgb_to_linear
# the lights are re-exported: vlfgl.rendering.PointLight etc. were their first home
from .lights import AmbientLight, DirectionalLight, PointLight, check_lights, default_lights  # noqa: F401
from .materials import surface_at
from .shading import add_light, draw_stored, light_terms

AO_DIRECTIONS = ("random", "field")     # render()'s ao_directions
MAX_SAMPLES_PER_PIXEL = 1024


# -- results --------------------------------------------------------------------------------------
@dataclass(repr=False)
class RenderResult:
    color: np.ndarray            # (H, W, 3) uint8, sRGB
    depth: np.ndarray            # (H, W) float32, depth along the camera's -Z, 0 on a miss
    normal: np.ndarray           # (H, W, 3) float32 world shading normal, zeros on a miss
    mesh_id: np.ndarray          # (H, W) int64, -1 on a miss
    linear: np.ndarray = dc_field(repr=False, default=None)   # (H, W, 3) float32 linear colour
    timings: dict = dc_field(default_factory=dict)            # seconds per stage
    rays: dict = dc_field(default_factory=dict)               # rays traced per kind

    def __repr__(self) -> str:
        h, w = self.color.shape[:2]
        total = self.timings.get("total")
        took = f", {total:.3f} s" if total is not None else ""
        return f"RenderResult({w}x{h}, {int(self.mask.sum())} pixels hit, rays {dict(self.rays)}{took})"

    @property
    def mask(self) -> np.ndarray:
        return self.depth > 0


class _Clock:
    STAGES = ("rays", "trace", "materials", "shadow", "ao", "shade", "encode")

    def __init__(self):
        # Every stage is listed, 0.0 when it did not run, so reports have the same keys.
        self.t = dict.fromkeys(self.STAGES, 0.0)

    def add(self, key, seconds):
        self.t[key] = self.t.get(key, 0.0) + seconds


def _timed(clock, key, fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    clock.add(key, time.perf_counter() - t0)
    return out


# -- helpers --------------------------------------------------------------------------------------
def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _normalize(v):
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _basis(n):
    """Two unit tangents (t, b) completing each unit normal n (Frisvad / Duff et al. 2017)."""
    sign = np.where(n[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    bb = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return t, bb


GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0      # the Fibonacci lattice's step


def cosine_hemisphere(normals, samples, rng):
    """(N*samples, 3) cosine-weighted unit directions about each normal (rows grouped per normal).
    A point's k samples are a Fibonacci lattice on the unit square ((j + 1/2) / k, j x golden
    ratio, modulo 1: evenly spread for any k) shifted by one random offset per point modulo 1
    (Cranley-Patterson rotation: unbiased, and no two points share a pattern), then mapped onto
    the hemisphere by the cosine-weighted disc map."""
    n = len(normals)
    k = int(samples)
    j = np.arange(k, dtype=np.float64)
    shift = rng.random((n, 2))
    base1 = np.mod((j + 0.5) / k + shift[:, :1], 1.0)
    base2 = np.mod(j * GOLDEN + shift[:, 1:], 1.0)
    phi = 2.0 * math.pi * base1
    r = np.sqrt(base2)
    x, y, z = r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1.0 - base2))
    t, b = _basis(normals)
    d = (x[:, :, None] * t[:, None, :] + y[:, :, None] * b[:, None, :] + z[:, :, None] * normals[:, None, :])
    return d.reshape(-1, 3)


def subpixel_samples(n_pixels, samples, rng):
    """The points inside each of n_pixels pixels where samples 2 .. ``samples`` look (the first
    is the centre): (samples - 1) arrays (n_pixels, 2) of (column, row) fractions in [0, 1).
    Sample j is the j-th point of the Halton sequence in bases 2 and 3 (low discrepancy: any
    first few of them spread over the pixel), shifted by one random offset per pixel (modulo 1),
    so that neighbouring pixels do not repeat one pattern."""
    shift = rng.random((n_pixels, 2))
    out = []
    for j in range(1, samples):
        h = np.array([_radical_inverse(j, 2), _radical_inverse(j, 3)])
        out.append(np.mod(h[None, :] + shift, 1.0))
    return out


def _radical_inverse(j: int, base: int) -> float:
    f, r = 1.0, 0.0
    while j > 0:
        f /= base
        r += f * (j % base)
        j //= base
    return r


def stored_cosine_directions(normals, samples, rng, directions):
    """(N*samples, 3) directions among ``directions``' stored vectors and their opposites on each
    normal's side, drawn with probability proportional to cos(angle to the normal) times the
    direction's solid angle (DirectionSet.solid_angles): the hemisphere's cosine-weighted
    integral as a quadrature over the stored set, so that every AO ray runs along a beam.
    Stratified: sample j of a point takes its uniform number from [j, j + 1) / samples."""
    V = np.ascontiguousarray(np.concatenate([directions.vectors, -directions.vectors]))
    area = np.ascontiguousarray(np.tile(directions.solid_angles(), 2))
    n, k = len(normals), int(samples)
    u = (np.arange(k)[None, :] + rng.random((n, k))) / k
    out = np.empty((n, k, 3))
    draw_stored(np.ascontiguousarray(normals, np.float64), V, area, u, out)
    return out.reshape(-1, 3)


# -- the renderer ---------------------------------------------------------------------------------
class _Tracer:
    def __init__(self, field, lights, shadows, ao_samples, ao_distance, epsilon, background,
                 materials, clock, rng):
        self.field = field
        self.scene = field.scene
        self.lights = lights
        self.shadows = shadows
        self.ao_samples = ao_samples
        self.ao_distance = ao_distance
        self.eps = epsilon
        self.background = background
        self.materials = materials
        self.clock = clock
        self.rng = rng
        self.rays = {"primary": 0, "shadow": 0, "ao": 0, "reflection": 0}
        self.footprint = (0.0, 0.0)     # Camera.footprint_model: a + b * distance
        self.ao_directions = "random"
        self.use_pencils = False
        self.camera_pencil = None       # the camera's pencil (pencil.py), when render uses one

    def trace(self, origins, dirs, t_min, t_max, kind):
        self.rays[kind] += len(origins)
        if kind == "primary" and self.camera_pencil is not None:
            # every camera ray leaves the eye: its pencil answers them (the same hits)
            return _timed(self.clock, "trace", self.camera_pencil.cast_rays, dirs, t_min=t_min, t_max=t_max)
        return _timed(self.clock, "trace", self.field.cast_rays, origins, dirs, t_min=t_min, t_max=t_max)

    def light_pencil(self, index, light):
        """The pencil around point light ``index`` (kept on the field), or None."""
        if not self.use_pencils:
            return None
        t0 = time.perf_counter()
        p = self.field._kept_pencil(("light", index), centre=np.asarray(light.position, np.float64))
        self.clock.add("pencils", time.perf_counter() - t0)
        return p

    def shadow_occluded(self, pencil, points, dirs, t_max):
        """Is each shadow segment from points along unit dirs up to t_max blocked: through the
        light's pencil (the segment traced from the light back to the point, which is the same
        segment: t in [1 - t_max / |light - point|, 1] of light + t (point - light)) when it has
        one."""
        if pencil is None:
            return self.occluded(points, dirs, t_max, "shadow")
        self.rays["shadow"] += len(points)
        far = np.linalg.norm(pencil.centre - points, axis=1)
        t_min = 1.0 - t_max / np.where(far > 0.0, far, 1.0)
        return _timed(self.clock, "shadow", pencil.occluded, points, t_min=np.clip(t_min, 0.0, 1.0))

    def occluded(self, origins, dirs, t_max, kind):
        self.rays[kind] += len(origins)
        return _timed(self.clock, kind, self.field.occluded, origins, dirs, t_max=t_max)

    def shade(self, origins, dirs, hits, depth_left, primary=False, travelled=None):
        """Linear colour (N, 3) for rays (unit dirs) and their hits; recursion for mirrors.

        travelled: (N,) distance each ray's path covered before its origin (0 for camera
        rays); with the camera's footprint_model it sizes the ray's footprint for texture filtering."""
        n = len(origins)
        out = np.empty((n, 3), np.float64)
        hit = np.isfinite(hits.t)
        out[~hit] = self.background
        if not hit.any():
            return out, None
        idx = np.flatnonzero(hit)
        every = len(idx) == n       # (a closed room): the rows as they are, no gathered copies
        d = dirs if every else dirs[idx]
        p = origins + d * hits.t[:, None] if every else origins[idx] + d * hits.t[idx, None]
        t0 = time.perf_counter()
        ng = np.array(hits.normal if every else hits.normal[idx], dtype=np.float64)
        ng *= np.where(_dot(ng, d) > 0, -1.0, 1.0)[:, None]  # double-sided: face the viewer
        dist = (hits.t if every else hits.t[idx]) + (0.0 if travelled is None else travelled[idx])
        surf = surface_at(self.scene, hits.mesh_id if every else hits.mesh_id[idx],
                          hits.prim_id if every else hits.prim_id[idx], hits.uv if every else hits.uv[idx], ng,
                          self.materials, footprint=self.footprint[0] + dist * self.footprint[1],
                          cos_view=np.abs(_dot(ng, d)))
        self.clock.add("materials", time.perf_counter() - t0)
        nrm = surf.normal
        albedo = surf.albedo.astype(np.float64)
        wo = -d
        origin_off = p + ng * self.eps
        shadow_off = origin_off + surf.lift          # shadow rays leave from the shading point
        color = np.zeros((len(idx), 3))

        ambient = np.zeros(3)
        for light in self.lights:
            if isinstance(light, AmbientLight):
                ambient += light.color * light.intensity
        if ambient.any():
            ao = np.ones(len(idx))
            if primary and self.ao_samples > 0:
                ao = self.ambient_occlusion(origin_off, ng)
            t0 = time.perf_counter()
            color += albedo * ambient * ao[:, None]
            self.clock.add("shade", time.perf_counter() - t0)

        m = len(idx)
        L = np.empty((m, 3))
        irr = np.empty(m)
        cos = np.empty(m)
        s_dir = np.empty((m, 3))
        s_tmax = np.empty(m)
        for k, light in enumerate(self.lights):
            if isinstance(light, AmbientLight):
                continue
            t0 = time.perf_counter()
            point = isinstance(light, PointLight)
            where = np.asarray(light.position if point else light.direction, np.float64)
            # towards the light; the shadow ray from the shading point (lifted off the facet
            # towards the smooth surface: shading.shading_lift), up to just before a point light
            light_terms(p, nrm, shadow_off, where, point, float(light.intensity), float(self.eps), L, irr, cos,
                        s_dir, s_tmax)
            # Lit where the shading normal faces the light, as a rasteriser shades: testing the
            # flat facet's normal too would cut a faceted band across every smooth surface's
            # lit side (the shadow terminator). On a flat face the two normals are one.
            lit = cos > 0
            self.clock.add("shade", time.perf_counter() - t0)
            if self.shadows and lit.any():
                li = np.flatnonzero(lit)
                pencil = self.light_pencil(k, light) if point else None
                occ = self.shadow_occluded(pencil, shadow_off[li], s_dir[li], s_tmax[li])
                lit[li[occ]] = False
            if not lit.any():
                continue
            t0 = time.perf_counter()
            add_light(color, lit, L, irr, cos, nrm, wo, albedo, surf.specular, surf.shininess,
                      np.asarray(light.color, np.float64))
            self.clock.add("shade", time.perf_counter() - t0)

        refl = surf.reflectivity.astype(np.float64)
        if depth_left > 0 and np.any(refl > 0):
            ri = np.flatnonzero(refl > 0)
            rd = d[ri] - 2.0 * _dot(d[ri], nrm[ri])[:, None] * nrm[ri]
            # A shading normal can tilt the mirror direction below the surface; use the
            # geometric one there so the reflected ray leaves on the viewer's side.
            below = _dot(rd, ng[ri]) <= 0
            if below.any():
                dg = d[ri][below]
                rd[below] = dg - 2.0 * _dot(dg, ng[ri][below])[:, None] * ng[ri][below]
            rd = _normalize(rd)
            ro = origin_off[ri]
            rh = self.trace(ro, rd, 0.0, np.inf, "reflection")
            rc, _ = self.shade(ro, rd, rh, depth_left - 1, travelled=dist[ri])
            k = refl[ri, None]
            color[ri] = (1.0 - k) * color[ri] + k * rc
        if every:
            return color, nrm
        out[idx] = color
        return out, nrm

    def ambient_occlusion(self, origins, normals, max_rays=1 << 20):
        """Unoccluded fraction (N,) of ``ao_samples`` cosine-weighted rays per point, traced in
        batches of at most ``max_rays`` rays to bound memory at large sizes."""
        k = self.ao_samples
        out = np.empty(len(origins))
        step = max(1, max_rays // k)
        for s in range(0, len(origins), step):
            e = min(s + step, len(origins))
            t0 = time.perf_counter()
            if self.ao_directions == "field":
                dirs = stored_cosine_directions(normals[s:e], k, self.rng, self.field.directions)
            else:
                dirs = cosine_hemisphere(normals[s:e], k, self.rng)
            o = np.repeat(origins[s:e], k, axis=0)
            self.clock.add("ao", time.perf_counter() - t0)
            occ = self.occluded(o, dirs, self.ao_distance, "ao")
            out[s:e] = 1.0 - occ.reshape(-1, k).mean(axis=1)
        return out


def render(field, cam: Camera, lights=None, shadows: bool = True, reflections: int = 0,
           ao_samples: int = 0, *, materials=None, background=(0.0, 0.0, 0.0), ao_distance=None,
           epsilon=None, seed: int = 0, ao_directions: str = "random",
           samples_per_pixel: int = 1, pencils: bool = True) -> RenderResult:
    """Ray-trace ``field``'s scene as seen by ``cam``.

    lights: a list of PointLight / DirectionalLight / AmbientLight (None: default_lights()).
    shadows: trace a shadow ray per hit and light.  reflections: mirror bounces for surfaces with
    reflectivity > 0.  ao_samples: cosine-weighted hemisphere rays per primary hit scaling the
    ambient term; they reach ``ao_distance`` (default 10% of the scene's bounding-box diagonal).
    ao_directions: "random" (a stratified cosine-weighted hemisphere per point) or "field": the
    field's stored directions on the normal's side, weighted by cosine and solid angle
    (stored_cosine_directions), each ray along a beam; a quadrature over the stored set, whose
    bias docs/rendering.md shows. samples_per_pixel: colour samples a pixel (anti-aliasing): the
    centre and k - 1 more at low-discrepancy points inside it (subpixel_samples), each with its
    own shadow, AO and mirror rays, their linear colours averaged; depth, normal and mesh_id
    stay the centre's.
    pencils: trace the camera's rays through a pencil around its eye and each point light's
    shadow rays through one around the light (VisibilityField.pencil; the same hits as the
    field's, faster), kept on the field and re-tiled when the camera or light moves.
    materials: {mesh_id: Material or dict} overrides for this call only.  background: sRGB colour
    (0-1 floats or 0-255 integers) of pixels that hit nothing, written as is (as pyrender's
    bg_color).  seed: random state of the AO samples (images are reproducible).
    """
    if not isinstance(cam, Camera):
        raise ValueError(f"cam: expected a vlfgl.Camera, got {type(cam).__name__}")
    for name in ("cast_rays", "occluded", "scene"):
        if not hasattr(field, name):
            raise ValueError(f"field: expected a VisibilityField (no attribute {name!r})")
    if isinstance(reflections, (bool, np.bool_)) or not isinstance(reflections, (int, np.integer)) \
            or not 0 <= reflections <= 16:
        raise ValueError(f"reflections: expected an integer in [0, 16], got {reflections!r}")
    if isinstance(ao_samples, (bool, np.bool_)) or not isinstance(ao_samples, (int, np.integer)) \
            or not 0 <= ao_samples <= 4096:
        raise ValueError(f"ao_samples: expected an integer in [0, 4096], got {ao_samples!r}")
    if ao_directions not in AO_DIRECTIONS:
        raise ValueError(f"ao_directions: expected one of {AO_DIRECTIONS}, got {ao_directions!r}")
    bg = np.asarray(background)
    if bg.shape != (3,):
        raise ValueError(f"background: expected an RGB triple, got {background!r}")
    if isinstance(samples_per_pixel, (bool, np.bool_)) or not isinstance(samples_per_pixel, (int, np.integer)) \
            or not 1 <= samples_per_pixel <= MAX_SAMPLES_PER_PIXEL:
        raise ValueError(f"samples_per_pixel: expected an integer in [1, {MAX_SAMPLES_PER_PIXEL}], "
                         f"got {samples_per_pixel!r}")
    bg_disp = bg.astype(np.float64) / 255.0 if np.issubdtype(bg.dtype, np.integer) else bg.astype(np.float64)
    if not (np.all(np.isfinite(bg_disp)) and bg_disp.min() >= 0 and bg_disp.max() <= 1):
        raise ValueError(f"background: components must lie in [0, 1] (or 0-255), got {background!r}")

    t_start = time.perf_counter()
    clock = _Clock()
    scene = field.scene
    lights = default_lights(scene, cam) if lights is None else check_lights(lights)
    b = scene.bounds()
    diag = float(np.linalg.norm(b[1] - b[0])) or 1.0
    eps = 1e-5 * diag if epsilon is None else float(epsilon)
    if not (eps >= 0 and math.isfinite(eps)):
        raise ValueError(f"epsilon: expected a non-negative number, got {epsilon!r}")
    ao_dist = 0.1 * diag if ao_distance is None else float(ao_distance)
    if not (ao_dist > 0):
        raise ValueError(f"ao_distance: expected a positive number, got {ao_distance!r}")

    t0 = time.perf_counter()
    origins, dirs = cam.generate_rays()
    t_min, t_max = cam.ray_window(dirs)
    clock.add("rays", time.perf_counter() - t0)

    tracer = _Tracer(field, lights, bool(shadows), int(ao_samples), ao_dist, eps,
                     srgb_to_linear(bg_disp).astype(np.float64), materials, clock,
                     np.random.default_rng(seed))
    tracer.ao_directions = ao_directions
    tracer.footprint = cam.footprint_model
    tracer.use_pencils = bool(pencils) and hasattr(field, "_kept_pencil")
    if tracer.use_pencils and not isinstance(cam, OrthographicCamera):
        t0 = time.perf_counter()
        tracer.camera_pencil = field._kept_pencil(("camera",), frustum=cam)
        clock.add("pencils", time.perf_counter() - t0)
    hits = tracer.trace(origins, dirs, t_min, t_max, "primary")
    linear, nrm = tracer.shade(origins, dirs, hits, int(reflections), primary=True)
    hit = np.isfinite(hits.t)
    seen = hit.copy()          # pixels any sample hit
    if samples_per_pixel > 1:
        # more samples inside each pixel (the centre is the first: depth, normals and ids stay
        # the centre's); their linear colours averaged
        total = linear.copy()
        for sub in subpixel_samples(cam.height * cam.width, int(samples_per_pixel), tracer.rng):
            t0 = time.perf_counter()
            o_s, d_s = cam.generate_rays(subpixel=sub)
            lo_s, hi_s = cam.ray_window(d_s)
            clock.add("rays", time.perf_counter() - t0)
            h_s = tracer.trace(o_s, d_s, lo_s, hi_s, "primary")
            lin_s, _ = tracer.shade(o_s, d_s, h_s, int(reflections), primary=True)
            total += lin_s
            seen |= np.isfinite(h_s.t)
        linear = total / samples_per_pixel

    t0 = time.perf_counter()
    H, W = cam.height, cam.width
    color = encode_srgb8(linear).reshape(H, W, 3)
    # Pixels no sample hit keep the background exactly as given (no sRGB round trip), as
    # pyrender does.
    color.reshape(-1, 3)[~seen] = np.round(bg_disp * 255.0).astype(np.uint8)
    if hit.all():       # every pixel hit (a closed room): whole rows, no gathered copies
        depth = cam.depth_of(origins + dirs * hits.t[:, None]).astype(np.float32)
        normal = nrm.astype(np.float32)
    else:
        depth = np.zeros(H * W, np.float32)
        if hit.any():
            depth[hit] = cam.depth_of(origins[hit] + dirs[hit] * hits.t[hit, None])
        normal = np.zeros((H * W, 3), np.float32)
        if nrm is not None:
            normal[hit] = nrm
    clock.add("encode", time.perf_counter() - t0)
    clock.t["total"] = time.perf_counter() - t_start
    return RenderResult(color=color, depth=depth.reshape(H, W), normal=normal.reshape(H, W, 3),
                        mesh_id=np.asarray(hits.mesh_id).reshape(H, W).astype(np.int64),
                        linear=linear.reshape(H, W, 3).astype(np.float32),
                        timings=dict(clock.t), rays=dict(tracer.rays))


def normal_image(result: RenderResult) -> np.ndarray:
    """(H, W, 3) uint8 picture of the shading normals (world xyz mapped from [-1, 1] to [0, 255])."""
    img = np.round((result.normal * 0.5 + 0.5) * 255.0).astype(np.uint8)
    img[~result.mask] = 0
    return img


def depth_image(result: RenderResult) -> np.ndarray:
    """(H, W, 3) uint8 grey picture of the depth (near bright, far dark, misses black)."""
    d = result.depth
    m = d > 0
    img = np.zeros(d.shape, np.uint8)
    if m.any():
        lo, hi = float(d[m].min()), float(d[m].max())
        span = hi - lo if hi > lo else 1.0
        img[m] = np.round(255.0 * (1.0 - 0.85 * (d[m] - lo) / span)).astype(np.uint8)
    return np.repeat(img[:, :, None], 3, axis=2)
