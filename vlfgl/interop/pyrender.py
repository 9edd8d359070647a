"""pyrender as the reference rasteriser: the same meshes, poses, camera and lights as vlfgl's.

This is the only module (with vlfgl.compare, which calls it) that imports pyrender, and it does
so inside functions: ``import vlfgl`` never loads it.  pyrender picks its OpenGL platform when
OpenGL is first imported, so ``PYOPENGL_PLATFORM`` defaults to "egl" (headless) before that.

Differences from a plain ``pyrender.OffscreenRenderer.render`` call, each there so that the two
renderers sample the same thing:

- faces are drawn double-sided (``SKIP_CULL_FACES``), as vlfgl's rays hit both sides;
- multisampling is off by default (``msaa=False``): pyrender renders into a 4x multisampled
  framebuffer and resolves depth from one sample, which sits about a third of a pixel off the
  pixel centre where vlfgl's primary rays go, so silhouettes would shift by a fraction of a pixel;
- each mesh is split into the faces vlfgl shades with interpolated vertex normals and those it
  shades flat (the crease-angle rule of vlfgl.materials), so shading matches too;
- meshes without visuals, and meshes with a colour override, get vlfgl's colour;
- the caller's EGL context (vlfgl's GL backend) survives pyrender's (see
  ``_keep_callers_egl_context``).
"""
from __future__ import annotations

import contextlib
import os

import numpy as np

from .._validate import as_int_in_range
from ..camera import Camera, OrthographicCamera
from .._linalg import box_corners


def _pyrender():
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import pyrender

    return pyrender


def camera_from_pyrender(node_or_camera, pose=None, width=None, height=None) -> Camera:
    """Camera.from_pyrender: a vlfgl Camera equal to a pyrender PerspectiveCamera or
    OrthographicCamera (or a Node holding one)."""
    pyrender = _pyrender()
    cam = node_or_camera
    if isinstance(node_or_camera, pyrender.Node):
        cam = node_or_camera.camera
        if cam is None:
            raise ValueError("node_or_camera: the node holds no camera")
        if pose is None:
            pose = node_or_camera.matrix
    if not isinstance(cam, (pyrender.PerspectiveCamera, pyrender.OrthographicCamera)):
        raise ValueError("node_or_camera: expected a pyrender.PerspectiveCamera or OrthographicCamera, or a "
                         f"Node with one, got {type(cam).__name__}")
    if pose is None:
        raise ValueError("pose: required when a bare camera (not a Node) is given")
    ar = cam.aspectRatio if isinstance(cam, pyrender.PerspectiveCamera) else cam.xmag / cam.ymag
    if width is None and height is None:
        height = 480
    if width is None:
        width = int(round(height * ar)) if ar else int(round(height * 4 / 3))
    elif height is None:
        height = int(round(width / ar)) if ar else int(round(width * 3 / 4))
    width = as_int_in_range("width", width, 1, 1 << 16)
    height = as_int_in_range("height", height, 1, 1 << 16)
    if ar and abs(ar - width / height) > 0.01 * ar:
        raise ValueError(f"width: {width}x{height} disagrees with the camera's aspectRatio {ar} "
                         "(vlfgl cameras have square pixels)")
    if isinstance(cam, pyrender.OrthographicCamera):
        return OrthographicCamera(cam.xmag, cam.ymag, width, height, pose, znear=cam.znear, zfar=cam.zfar)
    return Camera(cam.yfov, width, height, pose, znear=cam.znear, zfar=cam.zfar)


def scene_from_pyrender(pr_scene, dynamic=()):
    """Scene.from_pyrender: a vlfgl Scene of every triangle primitive of a pyrender.Scene's mesh
    nodes, each at its node's world pose; ``dynamic``: the nodes (or their names) that move."""
    pyrender = _pyrender()
    from ..scene import Scene

    if not isinstance(pr_scene, pyrender.Scene):
        raise ValueError(f"pr_scene: expected a pyrender.Scene, got {type(pr_scene).__name__}")
    moving = {d if isinstance(d, str) else id(d) for d in dynamic}
    scene = Scene()
    # pyrender keeps its nodes in a set: by name, for the same mesh ids from one run to the next
    for node in sorted(pr_scene.mesh_nodes, key=lambda n: (n.name is None, n.name or "")):
        pose = pr_scene.get_pose(node)
        is_dynamic = id(node) in moving or (node.name is not None and node.name in moving)
        for k, prim in enumerate(node.mesh.primitives):
            if prim.mode not in (None, pyrender.constants.GLTF.TRIANGLES):
                continue            # points and lines hold no triangles
            v = np.asarray(prim.positions, np.float64)
            f = (np.arange(len(v)).reshape(-1, 3) if prim.indices is None
                 else np.asarray(prim.indices, np.int64).reshape(-1, 3))
            if len(f) == 0:
                continue
            name = node.name or node.mesh.name or f"node{len(scene)}"
            scene.add((v, f), dynamic=is_dynamic, pose=pose,
                      name=name if len(node.mesh.primitives) == 1 else f"{name}/{k}")
    if len(scene) == 0:
        raise ValueError("pr_scene: holds no triangle mesh")
    return scene


def camera_to_pyrender(cam: Camera, zfar=None):
    """Camera.to_pyrender: the equivalent pyrender.PerspectiveCamera or OrthographicCamera (its
    pose is ``cam.pose``). A parallel view needs a far plane: ``zfar`` where the camera has
    none (pyrender's default otherwise)."""
    pyrender = _pyrender()
    if isinstance(cam, OrthographicCamera):
        far = cam.zfar if cam.zfar is not None else zfar
        extra = {} if far is None else {"zfar": far}
        return pyrender.OrthographicCamera(xmag=cam.xmag, ymag=cam.ymag, znear=cam.znear, **extra)
    return pyrender.PerspectiveCamera(yfov=cam.yfov, znear=cam.znear, zfar=cam.zfar, aspectRatio=cam.aspect)


@contextlib.contextmanager
def _single_sample(pyrender, enabled: bool):
    """While active, pyrender's multisampled renderbuffers are allocated with 0 samples
    (an ordinary single-sample buffer, per the GL spec), so the resolve blit is a plain copy."""
    if not enabled:
        yield
        return
    import pyrender.renderer as prr

    original = prr.glRenderbufferStorageMultisample

    def storage(target, samples, internalformat, width, height):
        return original(target, 0, internalformat, width, height)

    prr.glRenderbufferStorageMultisample = storage
    try:
        yield
    finally:
        prr.glRenderbufferStorageMultisample = original


@contextlib.contextmanager
def _keep_callers_egl_context():
    """Keep other EGL contexts of this process alive across a pyrender render.

    pyrender's delete calls eglTerminate on the device display, which is the very display (EGL
    hands out one handle per device) that vlfgl's GL tiler uses: terminating it destroys that
    context too. So while pyrender runs, eglTerminate does nothing (the display stays
    initialised). The tiler makes its own context current before each pass, so nothing needs
    restoring afterwards.
    """
    from OpenGL import EGL

    original = EGL.eglTerminate
    EGL.eglTerminate = lambda display: True
    try:
        yield
    finally:
        EGL.eglTerminate = original


def _pose_looking_along(direction):
    """A 4x4 rotation whose -Z axis is ``direction`` (pyrender's directional lights shine along -Z)."""
    z = -np.asarray(direction, dtype=np.float64)
    z /= np.linalg.norm(z)
    helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, y, z
    return pose


def _roughness(shininess: float) -> float:
    # The inverse of materials._material_from_source's roughness -> shininess mapping.
    return float(np.clip((2.0 / (shininess + 2.0)) ** 0.25, 0.05, 1.0))


def _pyrender_mesh(pyrender, scene, mid, overrides):
    import trimesh

    from ..materials import resolve

    rec = scene.mesh(mid)
    surf, mat = resolve(scene, mid, overrides)
    src = rec.source
    usable = isinstance(src, trimesh.Trimesh) and len(src.vertices) == len(rec.vertices) \
        and len(src.faces) == len(rec.faces)
    tm = src if usable else trimesh.Trimesh(rec.vertices, rec.faces, process=False)
    material = None
    shininess = mat.shininess if mat.shininess is not None else surf.shininess
    if mat.color is not None or surf.kind == "uniform":
        # surf.base is vlfgl's colour of a uniform mesh: the default grey without visuals, or the
        # material's base colour factor when it has no texture.
        color = mat.color if mat.color is not None else surf.base
        material = pyrender.MetallicRoughnessMaterial(
            baseColorFactor=[*np.asarray(color, dtype=float)[:3], 1.0], metallicFactor=0.0,
            roughnessFactor=_roughness(shininess), doubleSided=True)
    if surf.kind == "face":
        # pyrender cannot interpolate normals on a face-coloured mesh.
        mesh = pyrender.Mesh.from_trimesh(tm, material=material, smooth=False)
    else:
        smooth = surf.smooth_faces if mat.smooth is None else np.full(len(rec.faces), bool(mat.smooth))
        if smooth.all() or not smooth.any():
            mesh = pyrender.Mesh.from_trimesh(tm, material=material, smooth=bool(smooth.all()))
        else:
            parts = []
            for flag in (True, False):
                sub = tm.submesh([np.flatnonzero(smooth == flag)], append=True)
                parts.extend(pyrender.Mesh.from_trimesh(sub, material=material, smooth=flag).primitives)
            mesh = pyrender.Mesh(primitives=parts)
    if material is None and isinstance(getattr(tm.visual, "material", None), trimesh.visual.material.SimpleMaterial):
        # OBJ/MTL materials have no metalness, but pyrender's converter leaves its default
        # metallicFactor of 1, which turns them into dark metal; vlfgl shades them as dielectrics.
        for prim in mesh.primitives:
            prim.material.metallicFactor = 0.0
    return mesh


def build_pyrender_scene(scene, cam: Camera, lights=None, background=(0.0, 0.0, 0.0), materials=None):
    """A pyrender.Scene holding ``scene``'s meshes at their current poses, ``cam`` and ``lights``
    (vlfgl light objects; None: vlfgl.lights.default_lights)."""
    pyrender = _pyrender()
    from ..lights import AmbientLight, DirectionalLight, PointLight, check_lights, default_lights

    lights = default_lights(scene, cam) if lights is None else check_lights(lights)
    ambient = np.zeros(3)
    for light in lights:
        if isinstance(light, AmbientLight):
            ambient += light.color * light.intensity
    bg = np.asarray(background)
    bg = bg / 255.0 if np.issubdtype(bg.dtype, np.integer) else bg.astype(float)
    pr = pyrender.Scene(ambient_light=ambient, bg_color=[*bg, 1.0])
    for mid, rec in enumerate(scene.meshes):
        pr.add(_pyrender_mesh(pyrender, scene, mid, materials), pose=rec.pose, name=rec.name)
    far = None
    if isinstance(cam, OrthographicCamera) and cam.zfar is None:
        # beyond the scene's farthest corner: a parallel view's depth range has to end somewhere
        far = 1.01 * float(cam.depth_of(box_corners(scene.bounds())).max()) + 1e-6
        far = max(far, 2.0 * cam.znear + 1e-6)
    pr.add(camera_to_pyrender(cam, zfar=far), pose=cam.pose)
    for light in lights:
        if isinstance(light, PointLight):
            pose = np.eye(4)
            pose[:3, 3] = light.position
            pr.add(pyrender.PointLight(color=light.color, intensity=light.intensity), pose=pose)
        elif isinstance(light, DirectionalLight):
            pr.add(pyrender.DirectionalLight(color=light.color, intensity=light.intensity),
                   pose=_pose_looking_along(light.direction))
    return pr


def _orthographic_depth(depth, camera):
    """pyrender linearises every depth buffer as a perspective one's; a parallel view's buffer is
    linear in depth already: undo pyrender's mapping back to the buffer's NDC z, then map that
    to depth (ndc = (2 depth - far - near) / (far - near) for pyrender's orthographic
    projection)."""
    near, far = float(camera.znear), float(camera.zfar)
    d = np.asarray(depth, np.float64)
    out = np.zeros_like(d)
    hit = d > 0
    ndc = (far + near - 2.0 * near * far / d[hit]) / (far - near)
    out[hit] = 0.5 * (ndc * (far - near) + far + near)
    return out.astype(np.float32)


def render_reference(scene, cam: Camera, lights=None, width=None, height=None, *,
                     background=(0.0, 0.0, 0.0), materials=None, msaa: bool = False):
    """(color (H, W, 3) uint8, depth (H, W) float32) of ``scene`` through ``cam``, by pyrender.

    width, height: override the camera's image size (the field of view is kept).  Depth is
    pyrender's: along the camera's -Z axis, 0 where nothing is drawn.  No shadows (pyrender's
    shadow maps are approximate; vlfgl's are exact), no reflections.
    """
    if not isinstance(cam, Camera):
        raise ValueError(f"cam: expected a vlfgl.Camera, got {type(cam).__name__}")
    if width is not None or height is not None:
        w, h = cam.width if width is None else width, cam.height if height is None else height
        if isinstance(cam, OrthographicCamera):
            cam = OrthographicCamera(cam.xmag, cam.ymag, w, h, cam.pose, cam.znear, cam.zfar)
        else:
            cam = Camera(cam.yfov, w, h, cam.pose, cam.znear, cam.zfar)
    pyrender = _pyrender()
    pr = build_pyrender_scene(scene, cam, lights, background, materials)
    flags = pyrender.RenderFlags.SKIP_CULL_FACES
    with _single_sample(pyrender, not msaa), _keep_callers_egl_context():
        renderer = pyrender.OffscreenRenderer(cam.width, cam.height)
        try:
            color, depth = renderer.render(pr, flags=flags)
        finally:
            renderer.delete()
    if isinstance(cam, OrthographicCamera):
        depth = _orthographic_depth(depth, pr.main_camera_node.camera)
    return np.ascontiguousarray(color[:, :, :3], dtype=np.uint8), np.ascontiguousarray(depth, dtype=np.float32)
