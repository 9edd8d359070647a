"""Surface properties at ray hits, read from each mesh's trimesh visuals: the Material override,
each mesh's surface data (MeshSurface, cached), and their evaluation at N hits (surface_at).
Colour conversions are in colour.py, texture sampling in textures.py.

Colours follow glTF's (and pyrender's) convention so that both renderers agree: base colour
factors, face colours and vertex colours are linear RGB; textures are sRGB-encoded images and
are decoded to linear before filtering.  Texture coordinates follow trimesh / glTF / OpenGL:
(0, 0) is the image's bottom-left corner, v grows upwards, and the wrap mode is repeat.

Per-mesh arrays (linear colours, decoded textures, vertex normals) are computed once and cached
on the scene, keyed by mesh id and invalidated when the mesh's source object changes.  A
per-mesh :class:`Material` override (colour, specular, shininess, reflectivity) is stored on the
scene's mesh record with :func:`set_material`, or passed to a single render call.
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, replace

import numpy as np

# the colour and texture names stay importable from here, where they were first
from .colour import encode_srgb8, linear_to_srgb, srgb_to_linear  # noqa: F401
from .shading import smooth_surface
from .textures import mip_pyramid, sample_mipmapped, sample_texture, texel_density, texture_to_linear  # noqa: F401

DEFAULT_ALBEDO = (0.7, 0.7, 0.7)     # linear grey for meshes without visuals
DEFAULT_SPECULAR = 0.1
DEFAULT_SHININESS = 32.0
# Faces whose three vertex normals all lie within this angle of the face normal are shaded
# smoothly; others (box corners, cylinder rims: vertices shared across a hard edge) flat.
SMOOTH_CREASE_DEG = 40.0
FILTERS = ("trilinear", "bilinear", "nearest")


@dataclass(frozen=True)
class Material:
    """Override of a mesh's surface. Fields left None keep what the visuals (or defaults) say.

    color: linear RGB in [0, 1] (three floats) or 0-255 integers; replaces the visuals' colour.
    specular: Blinn-Phong specular weight in [0, 1].  shininess: Blinn-Phong exponent (> 0).
    reflectivity: mirror weight in [0, 1] (used when rendering with reflections > 0).
    smooth: interpolate vertex normals (True/False), or None for the crease-angle rule.
    filter: texture filtering: "trilinear" (mipmapped, the default, as OpenGL's
    LINEAR_MIPMAP_LINEAR), "bilinear" or "nearest" (both from the full-size texture only).
    """

    color: tuple | None = None
    specular: float | None = None
    shininess: float | None = None
    reflectivity: float | None = None
    smooth: bool | None = None
    filter: str | None = None

    def __post_init__(self):
        if self.color is not None:
            object.__setattr__(self, "color", tuple(_as_rgb("color", self.color).tolist()))
        for name, lo, hi in (("specular", 0.0, 1.0), ("reflectivity", 0.0, 1.0)):
            v = getattr(self, name)
            if v is not None:
                v = float(v)
                if not lo <= v <= hi:
                    raise ValueError(f"{name}: expected a number in [{lo}, {hi}], got {v}")
                object.__setattr__(self, name, v)
        if self.shininess is not None:
            v = float(self.shininess)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"shininess: expected a positive number, got {self.shininess!r}")
            object.__setattr__(self, "shininess", v)
        if self.filter is not None and self.filter not in FILTERS:
            raise ValueError(f"filter: expected one of {FILTERS}, got {self.filter!r}")

    def merged(self, other: "Material | None") -> "Material":
        """This material with the fields ``other`` sets replacing ours."""
        if other is None:
            return self
        return replace(self, **{k: getattr(other, k) for k in self.__dataclass_fields__
                                if getattr(other, k) is not None})


def _as_rgb(name: str, value) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape not in ((3,), (4,)):
        raise ValueError(f"{name}: expected an RGB triple, got shape {arr.shape}")
    if np.issubdtype(arr.dtype, np.integer):
        arr = arr.astype(np.float64) / 255.0
    arr = np.asarray(arr[:3], dtype=np.float64)
    if not np.all(np.isfinite(arr)) or arr.min() < 0 or arr.max() > 1:
        raise ValueError(f"{name}: expected components in [0, 1] (or 0-255 integers), got {arr.tolist()}")
    return arr


# -- per-mesh surface data ------------------------------------------------------------------------
@dataclass
class MeshSurface:
    """What shading needs of one mesh, in its local frame, computed once."""

    kind: str                          # "uniform", "face", "vertex" or "texture"
    base: np.ndarray                   # (3,) linear factor (the colour for "uniform")
    faces: np.ndarray                  # (F, 3) int64
    face_colors: np.ndarray | None = None    # (F, 3) float32 linear
    vertex_colors: np.ndarray | None = None  # (V, 3) float32 linear
    uv: np.ndarray | None = None             # (V, 2) float64
    texture: np.ndarray | None = None        # (h, w, 3) float32 linear
    vertex_normals: np.ndarray | None = None  # (V, 3) float64 unit, local frame
    smooth_faces: np.ndarray | None = None    # (F,) bool: faces shaded with vertex normals
    specular: float = DEFAULT_SPECULAR
    shininess: float = DEFAULT_SHININESS
    reflectivity: float = 0.0
    filter: str = "trilinear"
    mips: list | None = None                 # [texture, half size, ...] down to 1x1 (box filtered)
    texel_density: np.ndarray | None = None  # (F,) texels per local length unit, per face


def _color_rows(colors) -> np.ndarray:
    c = np.asarray(colors)
    if np.issubdtype(c.dtype, np.integer):
        c = c.astype(np.float32) / 255.0
    return np.ascontiguousarray(c[:, :3], dtype=np.float32)


def _material_from_source(source):
    """Base colour, texture, specular, shininess from a trimesh material (PBR or Simple).

    The highlight follows the material's roughness as pyrender reads it: a PBRMaterial's
    roughnessFactor (glTF's default 1 when absent); for a SimpleMaterial (OBJ/MTL) pyrender's
    roughness = (2 / (Ns + 2)) ** 0.25 from the glossiness Ns.
    """
    base = np.ones(3)
    image = None
    if source is None:
        return base, image, DEFAULT_SPECULAR, DEFAULT_SHININESS
    factor = getattr(source, "baseColorFactor", None)
    if factor is None:
        factor = getattr(source, "diffuse", None)
    if factor is not None:
        f = np.asarray(factor)
        base = (f[:3].astype(np.float64) / 255.0) if np.issubdtype(f.dtype, np.integer) else f[:3].astype(np.float64)
    image = getattr(source, "baseColorTexture", None)
    if image is None:
        image = getattr(source, "image", None)
    if hasattr(source, "roughnessFactor"):
        rough = 1.0 if source.roughnessFactor is None else float(source.roughnessFactor)
    else:
        ns = getattr(source, "glossiness", None)
        ns = 1.0 if ns is None else float(np.ravel(ns)[0])
        rough = (2.0 / (max(ns, 0.0) + 2.0)) ** 0.25
    specular, shininess = roughness_to_phong(rough)
    return base, image, specular, shininess


def roughness_to_phong(roughness: float):
    """(specular weight, Blinn-Phong exponent) looking about like a PBR roughness: rough
    surfaces get a weak, wide highlight, smooth ones a strong, tight one."""
    r = float(np.clip(roughness, 0.05, 1.0))
    return 0.04 + 0.3 * (1.0 - r), max(2.0, 2.0 / r ** 4 - 2.0)


def build_surface(record) -> MeshSurface:
    """MeshSurface of a scene MeshRecord from its source trimesh's visuals."""
    faces = record.faces
    src = record.source
    nv = len(record.vertices)
    surf = MeshSurface(kind="uniform", base=np.array(DEFAULT_ALBEDO), faces=faces)
    visual = getattr(src, "visual", None)
    kind = getattr(visual, "kind", None) if visual is not None else None
    # Visuals only apply when they describe the very vertices and faces the scene holds.
    same_topology = src is not None and len(src.vertices) == nv and len(src.faces) == len(faces)
    if same_topology and kind == "face":
        surf.kind, surf.base = "face", np.ones(3)
        surf.face_colors = _color_rows(visual.face_colors)
    elif same_topology and kind == "vertex":
        surf.kind, surf.base = "vertex", np.ones(3)
        surf.vertex_colors = _color_rows(visual.vertex_colors)
    elif same_topology and kind == "texture":
        base, image, surf.specular, surf.shininess = _material_from_source(getattr(visual, "material", None))
        surf.base = base
        uv = getattr(visual, "uv", None)
        if image is not None and uv is not None and len(uv) == nv:
            surf.kind = "texture"
            surf.uv = np.ascontiguousarray(np.asarray(uv, dtype=np.float64)[:, :2])
            surf.texture = texture_to_linear(image)
            surf.mips = mip_pyramid(surf.texture)
            surf.texel_density = texel_density(record.vertices, faces, surf.uv, surf.texture.shape)
    if same_topology:
        try:
            vn = np.asarray(src.vertex_normals, dtype=np.float64)
        except Exception:  # degenerate meshes can fail here; flat shading is always available
            vn = None
        if vn is not None and vn.shape == (nv, 3) and np.all(np.isfinite(vn)):
            surf.vertex_normals = vn
    surf.smooth_faces = _smooth_faces(record.vertices, faces, surf.vertex_normals)
    return surf


def _smooth_faces(vertices, faces, vertex_normals):
    if vertex_normals is None or len(faces) == 0:
        return np.zeros(len(faces), bool)
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(fn, axis=1)
    fn = fn / np.where(ln > 0, ln, 1.0)[:, None]
    vn = vertex_normals[faces]                                  # (F, 3, 3)
    cosines = np.abs(np.einsum("fj,fkj->fk", fn, vn))           # sign-free: winding may vary
    return (ln > 0) & np.all(cosines >= math.cos(math.radians(SMOOTH_CREASE_DEG)), axis=1)


# -- the surfaces' cache, kept beside the scene (Scene itself knows nothing of shading); the
# overrides live on the scene's mesh records ----------------------------------------------------
_SURFACES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def set_material(scene, mesh_id, material: Material | None = None, **fields) -> Material:
    """Attach an override to mesh ``mesh_id`` of ``scene``; fields merge into any earlier one.

    ``set_material(scene, mid, reflectivity=0.8)`` or ``set_material(scene, mid, Material(...))``.
    """
    rec = scene.mesh(mesh_id)  # raises ValueError on an unknown id
    new = (material or Material()).merged(Material(**fields))
    rec.material = (rec.material or Material()).merged(new)
    return rec.material


def get_material(scene, mesh_id) -> Material:
    return scene.mesh(mesh_id).material or Material()


def clear_material(scene, mesh_id=None) -> None:
    for rec in scene.meshes if mesh_id is None else [scene.mesh(mesh_id)]:
        rec.material = None


def mesh_surface(scene, mesh_id) -> MeshSurface:
    """The cached MeshSurface of a mesh (rebuilt when its source or geometry object changed)."""
    rec = scene.mesh(mesh_id)
    table = _SURFACES.setdefault(scene, {})
    key = int(mesh_id)
    entry = table.get(key)
    if entry is None or entry[0] is not rec.source or entry[1] is not rec.faces:
        surf = None
        if rec.source is not None:
            # glTF scenes instance one geometry at several nodes (a truck's wheels): meshes of
            # one source share its surface (textures and mipmaps decoded once).
            for other in table.values():
                if other[0] is rec.source and np.array_equal(other[1], rec.faces):
                    surf = other[2]
                    break
        entry = (rec.source, rec.faces, surf if surf is not None else build_surface(rec))
        table[key] = entry
    return entry[2]


def resolve(scene, mesh_id, overrides=None) -> tuple[MeshSurface, Material]:
    """Surface data and the effective override (scene's, then the per-call ``overrides``)."""
    surf = mesh_surface(scene, mesh_id)
    mat = get_material(scene, mesh_id)
    if overrides:
        extra = overrides.get(int(mesh_id))
        if extra is not None:
            if not isinstance(extra, Material):
                extra = Material(**extra)
            mat = mat.merged(extra)
    return surf, mat


@dataclass
class SurfaceSample:
    """Per-hit shading inputs (N rows)."""

    albedo: np.ndarray        # (N, 3) float32 linear
    specular: np.ndarray      # (N,) float32
    shininess: np.ndarray     # (N,) float32
    reflectivity: np.ndarray  # (N,) float32
    normal: np.ndarray        # (N, 3) float64 unit shading normal, world space
    # (N, 3) float64 world offset from the hit point to its shading point (shading.shading_lift:
    # zero on flat faces), where shadow rays start
    lift: np.ndarray


def surface_at(scene, mesh_id, prim_id, uv, geometric_normal, overrides=None, footprint=None,
               cos_view=None) -> SurfaceSample:
    """Shading inputs at N hits (all hits, mesh_id >= 0).  One vectorised pass per mesh.

    geometric_normal: (N, 3) unit world normals, already turned towards the viewer.
    footprint: (N,) world width of the ray's pixel at the hit (distance travelled times the
    pixel's angle), and cos_view (N,) |cos| of the viewing angle there: with both, textures are
    mip-mapped (the level where one texel covers the pixel's footprint stretched by 1/cos, as
    OpenGL picks it); without, the full-size texture is filtered.
    """
    mesh_id = np.asarray(mesh_id)
    prim_id = np.asarray(prim_id)
    uv = np.asarray(uv, dtype=np.float64)
    n = len(mesh_id)
    albedo = np.empty((n, 3), np.float32)
    spec = np.empty(n, np.float32)
    shin = np.empty(n, np.float32)
    refl = np.empty(n, np.float32)
    normal = np.array(geometric_normal, dtype=np.float64, copy=True)
    lift = np.zeros((n, 3))
    if n == 0:
        return SurfaceSample(albedo, spec, shin, refl, normal, lift)
    order = np.argsort(mesh_id, kind="stable")
    ids, starts = np.unique(mesh_id[order], return_index=True)
    ends = np.append(starts[1:], n)
    for mid, s, e in zip(ids, starts, ends):
        rows = order[s:e]
        surf, mat = resolve(scene, int(mid), overrides)
        f = prim_id[rows]
        w1 = uv[rows, 0:1]
        w2 = uv[rows, 1:2]
        w0 = 1.0 - w1 - w2
        corners = surf.faces[f]
        if mat.color is not None:
            a = np.broadcast_to(np.asarray(mat.color, np.float32), (len(rows), 3))
        elif surf.kind == "face":
            a = surf.face_colors[f] * surf.base.astype(np.float32)
        elif surf.kind == "vertex":
            vc = surf.vertex_colors
            a = (vc[corners[:, 0]] * w0 + vc[corners[:, 1]] * w1 + vc[corners[:, 2]] * w2)
        elif surf.kind == "texture":
            tuv = surf.uv
            t = tuv[corners[:, 0]] * w0 + tuv[corners[:, 1]] * w1 + tuv[corners[:, 2]] * w2
            filt = mat.filter or surf.filter
            if filt == "trilinear" and footprint is not None:
                pose = scene.mesh(int(mid)).pose
                # Texels per world unit: the local density over the pose's (mean) scale.
                scale = abs(np.linalg.det(pose[:3, :3])) ** (1.0 / 3.0) or 1.0
                cosv = np.maximum(np.asarray(cos_view)[rows], 0.05) if cos_view is not None else 1.0
                texels = np.asarray(footprint)[rows] / cosv * surf.texel_density[f] / scale
                with np.errstate(divide="ignore"):
                    lod = np.log2(np.maximum(texels, 1e-12))
                a = sample_mipmapped(surf.mips, t, lod)
            else:
                a = sample_texture(surf.texture, t, "nearest" if filt == "nearest" else "bilinear")
            a = a * surf.base.astype(np.float32)
        else:
            a = np.broadcast_to(surf.base.astype(np.float32), (len(rows), 3))
        albedo[rows] = a
        spec[rows] = surf.specular if mat.specular is None else mat.specular
        shin[rows] = surf.shininess if mat.shininess is None else mat.shininess
        refl[rows] = surf.reflectivity if mat.reflectivity is None else mat.reflectivity
        smooth = surf.smooth_faces[f] if mat.smooth is None else np.full(len(rows), bool(mat.smooth))
        if surf.vertex_normals is not None and smooth.any():
            rec = scene.mesh(int(mid))
            lin = np.ascontiguousarray(rec.pose[:3, :3])
            keep = np.flatnonzero(smooth)
            smooth_surface(rows[keep].astype(np.int64), surf.faces, f[keep].astype(np.int64),
                           np.ascontiguousarray(w1[keep, 0]), np.ascontiguousarray(w2[keep, 0]),
                           rec.vertices, surf.vertex_normals, np.linalg.inv(lin), lin,
                           normal, normal, lift)
    return SurfaceSample(albedo, spec, shin, refl, normal, lift)

