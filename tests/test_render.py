"""The renderer on small procedural scenes whose right answer is known: depth, shading units,
shadows, mirrors, ambient occlusion, face/vertex colours, textures (tiny known ones and the
real files' texels), dynamic updates, bad input."""
import math

import numpy as np
import pytest
import trimesh
import imageio.v3 as iio
from PIL import Image

from vlfgl import Scene, VisibilityField
from vlfgl.camera import Camera
from vlfgl.colour import encode_srgb8
from vlfgl.materials import Material, mesh_surface, set_material
from vlfgl.textures import mip_pyramid, sample_texture
from vlfgl.rendering import AmbientLight, DirectionalLight, PointLight, render

from support.scenes import shared_scene


def _field(scene):
    # Small direction set and tile grid: exact either way, and quick to build in tests.
    return VisibilityField(scene, level=2, resolution=32, backend="cpu")


def _quad(corners):
    return trimesh.Trimesh(np.asarray(corners, float), [[0, 1, 2], [0, 2, 3]], process=False)


def _floor(half=2.0, y=0.0):
    return _quad([[-half, y, half], [half, y, half], [half, y, -half], [-half, y, -half]])


def _px(img, cam, point):
    col, row = cam.project(np.asarray([point], float))[0]
    return img[int(row), int(col)].astype(int)


def test_depth_of_a_plane_and_misses():
    scene = Scene()
    scene.add(_quad([[-1, -1, -3], [1, -1, -3], [1, 1, -3], [-1, 1, -3]]))
    cam = Camera(math.radians(90), 40, 30, np.eye(4))
    img = render(_field(scene), cam, lights=[AmbientLight(intensity=1.0)])
    assert img.color.shape == (30, 40, 3) and img.color.dtype == np.uint8
    assert img.depth.shape == (30, 40) and img.depth.dtype == np.float32
    # The quad spans |x|, |y| <= 1 at depth 3, i.e. tan = 1/3 of the half-field (tan 45 deg = 1).
    o, d = cam.generate_rays()
    hit = (np.abs(d[:, 0] / -d[:, 2]) < 1 / 3) & (np.abs(d[:, 1] / -d[:, 2]) < 1 / 3)
    assert np.array_equal(img.mask.ravel(), hit)
    assert np.allclose(img.depth.ravel()[hit], 3.0, rtol=1e-6)
    assert np.all(img.depth.ravel()[~hit] == 0)
    assert np.all(img.color.reshape(-1, 3)[~hit] == 0)          # default black background
    assert {"trace", "shade", "total"} <= set(img.timings)


def test_lambert_units_match_pyrender_convention():
    # A white-ish plane facing a directional light of irradiance pi: radiance = albedo exactly.
    scene = Scene()
    mid = scene.add(_quad([[-5, -5, -2], [5, -5, -2], [5, 5, -2], [-5, 5, -2]]))
    cam = Camera(math.radians(40), 8, 6, np.eye(4))
    mats = {mid: Material(color=(0.5, 0.25, 0.1), specular=0.0)}
    img = render(_field(scene), cam, lights=[DirectionalLight((0, 0, -1), intensity=math.pi)],
                 materials=mats)
    want = encode_srgb8(np.array([0.5, 0.25, 0.1]))
    assert np.all(np.abs(img.color.reshape(-1, 3).astype(int) - want) <= 1)
    # Tilting the light by 60 degrees halves the irradiance.
    tilt = (0, -math.sin(math.radians(60)), -math.cos(math.radians(60)))
    img2 = render(_field(scene), cam, lights=[DirectionalLight(tilt, intensity=math.pi)], materials=mats)
    want2 = encode_srgb8(np.array([0.25, 0.125, 0.05]))
    assert np.all(np.abs(img2.color.reshape(-1, 3).astype(int) - want2) <= 1)


def _shadow_scene():
    scene = Scene()
    scene.add(_floor())
    box = trimesh.creation.box((0.5, 0.5, 0.5))
    box.apply_translation((0, 0.75, 0))
    scene.add(box)
    cam = Camera.look_at((0, 5, 4), (0, 0, 0), (0, 1, 0), math.radians(50), 96, 72)
    return scene, cam


def test_shadowed_point_is_darker_than_a_lit_one():
    scene, cam = _shadow_scene()
    field = _field(scene)
    lights = [PointLight((0, 3, 0), intensity=30.0)]
    on = render(field, cam, lights=lights, shadows=True).color
    off = render(field, cam, lights=lights, shadows=False).color
    under, beside = (0.0, 0.0, 0.0), (1.2, 0.0, 0.0)
    assert _px(on, cam, beside).sum() > 150
    assert _px(on, cam, under).sum() == 0            # no ambient: a shadow is black
    # Without shadow rays the point under the box is the brighter one (nearer the light), so
    # the darkness above comes from the shadow ray alone.
    assert _px(off, cam, under).sum() > _px(off, cam, beside).sum()
    assert np.array_equal(_px(on, cam, beside), _px(off, cam, beside))


def test_mirror_shows_what_is_in_front_of_it():
    scene = Scene()
    mirror = scene.add(_quad([[-2, -2, -2], [2, -2, -2], [2, 2, -2], [-2, 2, -2]]))
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.6)
    ball.apply_translation((0, 0, 3.0))              # behind the camera: never seen directly
    red = scene.add(ball)
    set_material(scene, mirror, color=(0.3, 0.3, 0.3), reflectivity=1.0, specular=0.0)
    set_material(scene, red, color=(0.9, 0.05, 0.05))
    cam = Camera(math.radians(40), 48, 36, Camera.look_at((0, 0, 1.5), (0, 0, -2)).pose)
    field = _field(scene)
    lights = [AmbientLight(intensity=1.0)]
    direct = render(field, cam, lights=lights, reflections=0).color
    mirrored = render(field, cam, lights=lights, reflections=1).color
    c = direct[18, 24].astype(int)
    assert abs(c[0] - c[1]) <= 1 and abs(c[1] - c[2]) <= 1           # plain grey mirror
    assert not np.any((direct[..., 0].astype(int) - direct[..., 1]) > 50)
    m = mirrored[18, 24].astype(int)
    assert m[0] > 200 and m[1] < 80 and m[2] < 80                    # the red ball
    # The ball covers the middle of the mirror only; the mirror's edge reflects empty space.
    assert mirrored[1, 1].sum() == 0


def test_ambient_occlusion_darkens_a_crease():
    scene = Scene()
    scene.add(_quad([[0, 0, 2], [4, 0, 2], [4, 0, -2], [0, 0, -2]]))       # floor, x >= 0
    scene.add(_quad([[0, 0, 2], [0, 0, -2], [0, 4, -2], [0, 4, 2]]))       # wall at x = 0
    cam = Camera.look_at((3.5, 2.5, 0.3), (0.8, 0.0, 0.0), (0, 1, 0), math.radians(60), 80, 60)
    field = _field(scene)
    lights = [AmbientLight(intensity=1.0)]
    flat = render(field, cam, lights=lights).color
    ao = render(field, cam, lights=lights, ao_samples=64, ao_distance=1.0).color
    near, far = (0.06, 0.0, 0.0), (2.5, 0.0, 0.0)
    assert abs(_px(flat, cam, near).sum() - _px(flat, cam, far).sum()) <= 3
    assert _px(ao, cam, far).sum() >= _px(flat, cam, far).sum() - 3      # open floor: unoccluded
    assert _px(ao, cam, near).sum() < 0.8 * _px(ao, cam, far).sum()
    again = render(field, cam, lights=lights, ao_samples=64, ao_distance=1.0).color
    assert np.array_equal(ao, again)                                     # seeded: reproducible
    # the same through the field's stored directions: the open floor unoccluded, the crease
    # dark. Its visible fraction there is 1/2 (the wall takes half the cosine-weighted
    # hemisphere); the stored set's quadrature counts the directions lying in the wall's plane
    # as open, with their whole cells: about 0.6 at this level (docs/rendering.md)
    stored = render(field, cam, lights=lights, ao_samples=64, ao_distance=1.0, ao_directions="field")
    flat_linear = render(field, cam, lights=lights).linear
    assert _px(stored.color, cam, far).sum() >= _px(flat, cam, far).sum() - 3
    col, row = cam.project(np.asarray([near], float))[0]
    visible = stored.linear[int(row), int(col)].mean() / flat_linear[int(row), int(col)].mean()
    assert 0.45 < visible < 0.7, visible


def test_stored_cosine_directions_follow_cosine_times_solid_angle():
    from vlfgl.directions import DirectionSet
    from vlfgl.rendering import stored_cosine_directions

    ds = DirectionSet(level=2)
    V = np.concatenate([ds.vectors, -ds.vectors])
    area = np.tile(ds.solid_angles(), 2)
    assert np.isclose(ds.solid_angles().sum(), 2.0 * np.pi) and np.all(ds.solid_angles() > 0)
    assert np.allclose(DirectionSet(level=0).solid_angles(), np.pi / 2, rtol=0.01)   # a cube's 8 corners
    rng = np.random.default_rng(3)
    normals = rng.normal(size=(3, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    k = 40_000
    d = stored_cosine_directions(normals, k, rng, ds).reshape(3, k, 3)
    for n, dirs in zip(normals, d):
        idx = np.argmax(dirs @ V.T, axis=1)
        assert np.allclose(V[idx], dirs, atol=0.0)          # exactly stored vectors ...
        assert np.all(dirs @ n > 0)                          # ... on the normal's side
        w = np.maximum(V @ n, 0.0) * area
        want = w / w.sum()
        got = np.bincount(idx, minlength=len(V)) / k
        assert np.abs(got - want).max() < 5.0 * np.sqrt(want.max() / k)


TEXELS = np.array([[[200, 30, 40], [20, 180, 60]],
                   [[30, 50, 210], [240, 240, 230]]], np.uint8)


def test_sample_texture_convention():
    tex = TEXELS.astype(np.float32)
    uv = np.array([[0.25, 0.75], [0.75, 0.75], [0.25, 0.25], [0.75, 0.25],
                   [1.25, 0.75], [-0.75, -0.25]])                     # the last two wrap
    want = [TEXELS[0, 0], TEXELS[0, 1], TEXELS[1, 0], TEXELS[1, 1], TEXELS[0, 0], TEXELS[0, 0]]
    for f in ("nearest", "bilinear"):
        assert np.allclose(sample_texture(tex, uv, f), want), f
    # Bilinear halfway between the two top texel centres blends them equally.
    assert np.allclose(sample_texture(tex, [[0.5, 0.75]], "bilinear")[0], (tex[0, 0] + tex[0, 1]) / 2)
    # And with repeat, halfway across the u = 0 seam blends the left and right columns.
    assert np.allclose(sample_texture(tex, [[0.0, 0.75]], "bilinear")[0], (tex[0, 0] + tex[0, 1]) / 2)


@pytest.mark.parametrize("filt", ["nearest", "bilinear", "trilinear"])
def test_textured_quad_shows_the_right_texels(filt):
    scene = Scene()
    quad = _quad([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])
    # trimesh's default SimpleMaterial diffuse is 40% grey, which multiplies the texture (in
    # pyrender too): ask for white.
    material = trimesh.visual.material.SimpleMaterial(image=Image.fromarray(TEXELS), diffuse=(255, 255, 255, 255))
    quad.visual = trimesh.visual.TextureVisuals(uv=[[0, 0], [1, 0], [1, 1], [0, 1]], material=material)
    mid = scene.add(quad)
    # Pixels 0.04 wide at the quad: the quadrant centres (+-0.5) fall on pixel centres.
    cam = Camera.look_at((0, 0, 2.2), (0, 0, 0), (0, 1, 0), 2 * math.atan(32 * 0.04 / 2.2), 64, 64)
    img = render(_field(scene), cam, lights=[AmbientLight(intensity=1.0)],
                 materials={mid: Material(filter=filt, specular=0.0)}).color
    # Quadrant centres are texel centres, so every filter gives the texel's own colour
    # (the texture is magnified: trilinear stays on the full-size level).
    tol = 2
    for point, texel in [((-0.5, 0.5, 0), TEXELS[0, 0]), ((0.5, 0.5, 0), TEXELS[0, 1]),
                         ((-0.5, -0.5, 0), TEXELS[1, 0]), ((0.5, -0.5, 0), TEXELS[1, 1])]:
        assert np.all(np.abs(_px(img, cam, point) - texel) <= tol), (point, filt)
    if filt == "nearest":
        # Nearest: every pixel well inside a quadrant is exactly its texel.
        for (u0, v0), texel in [((-1, 1), TEXELS[0, 0]), ((1, -1), TEXELS[1, 1])]:
            for fx in (0.1, 0.5, 0.9):
                for fy in (0.1, 0.5, 0.9):
                    p = (u0 * fx, v0 * fy, 0)
                    assert np.all(np.abs(_px(img, cam, p) - texel) <= 1), p


def test_mip_pyramid_halves_and_keeps_the_mean():
    tex = np.random.default_rng(1).random((12, 20, 3)).astype(np.float32)
    levels = mip_pyramid(tex)
    assert [lv.shape[:2] for lv in levels] == [(12, 20), (6, 10), (3, 5), (2, 3), (1, 2), (1, 1)]
    assert np.allclose(levels[1].mean(axis=(0, 1)), tex.mean(axis=(0, 1)), atol=1e-6)


def test_minified_texture_is_filtered_not_aliased():
    # A 64x64 checkerboard of single-texel squares on a quad covering about 16x16 pixels:
    # several texels per pixel.  Mipmapped sampling sees the average grey everywhere; picking
    # the nearest texel sees black or white at random.
    checker = (np.indices((64, 64)).sum(axis=0) % 2 * 255).astype(np.uint8)
    image = Image.fromarray(np.repeat(checker[:, :, None], 3, axis=2))
    scene = Scene()
    quad = _quad([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])
    material = trimesh.visual.material.SimpleMaterial(image=image, diffuse=(255, 255, 255, 255))
    quad.visual = trimesh.visual.TextureVisuals(uv=[[0, 0], [1, 0], [1, 1], [0, 1]], material=material)
    mid = scene.add(quad)
    field = _field(scene)
    cam = Camera.look_at((0, 0, 7.0), (0, 0, 0), (0, 1, 0), math.radians(60), 48, 48)
    px = []
    for filt in ("trilinear", "nearest"):
        img = render(field, cam, lights=[AmbientLight(intensity=1.0)],
                     materials={mid: Material(filter=filt, specular=0.0)})
        inner = img.color[20:28, 20:28, 0].astype(int)        # well inside the quad
        px.append(inner)
    grey = int(encode_srgb8(np.array([0.5]))[0])
    assert np.all(np.abs(px[0] - grey) <= 12)
    assert px[1].std() > 40


@pytest.mark.parametrize("name", ["fuze.obj", "Duck.glb", "CesiumMilkTruck.glb"])
def test_real_textures_sampled_as_trimesh_reads_them(name):
    path = shared_scene(name)
    scene = Scene.from_trimesh(trimesh.load(path, force="scene"))
    checked = 0
    for mid, rec in enumerate(scene.meshes):
        surf = mesh_surface(scene, mid)
        if surf.kind != "texture":
            continue
        mat = rec.source.visual.material
        image = getattr(mat, "baseColorTexture", None) or getattr(mat, "image", None)
        uv = surf.uv
        theirs = trimesh.visual.color.uv_to_color(uv, image)[:, :3].astype(int)
        ours = encode_srgb8(sample_texture(surf.texture, uv, "nearest")).astype(int)
        flipped = encode_srgb8(sample_texture(surf.texture, np.c_[uv[:, 0], 1 - uv[:, 1]], "nearest")).astype(int)
        # trimesh rounds to the nearest of (w - 1) steps rather than flooring into w texels, so
        # some vertices land one texel over (detailed textures differ a lot there): most
        # vertices must agree closely, and far better than with v the other way up.
        close = (np.abs(ours - theirs).max(axis=1) <= 8).mean()
        assert close >= 0.8, (name, mid, close)
        err, err_flipped = np.abs(ours - theirs).mean(), np.abs(flipped - theirs).mean()
        assert err_flipped > 5 * err + 5, (name, mid, err, err_flipped)
        checked += 1
    assert checked > 0


def test_face_and_vertex_colours():
    scene = Scene()
    tri = trimesh.Trimesh([[-1, -1, -2], [1, -1, -2], [0, 1, -2]], [[0, 1, 2]], process=False)
    tri.visual = trimesh.visual.ColorVisuals(tri, vertex_colors=[[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255]])
    scene.add(tri)
    cam = Camera(math.radians(90), 60, 60, np.eye(4))
    lights = [AmbientLight(intensity=1.0)]
    img = render(_field(scene), cam, lights=lights, materials={0: Material(specular=0.0)})
    centroid = (0.0, -1.0 / 3.0, -2.0)
    want = encode_srgb8(np.full(3, 1.0 / 3.0))                  # linear mean of the corners
    assert np.all(np.abs(_px(img.color, cam, centroid) - want) <= 6)
    near_red = (-0.8, -0.9, -2.0)
    c = _px(img.color, cam, near_red)
    assert c[0] > 200 and c[1] < 120 and c[2] < 120

    scene2 = Scene()
    quad = _quad([[-1, -1, -2], [1, -1, -2], [1, 1, -2], [-1, 1, -2]])
    quad.visual = trimesh.visual.ColorVisuals(quad, face_colors=[[255, 128, 0, 255], [0, 64, 255, 255]])
    scene2.add(quad)
    img2 = render(_field(scene2), cam, lights=lights, materials={0: Material(specular=0.0)}).color
    # Face 0 = (0, 1, 2): the lower-right half; face 1 the upper-left.
    assert np.all(np.abs(_px(img2, cam, (0.6, -0.6, -2)) - encode_srgb8(np.array([1.0, 128 / 255, 0.0]))) <= 1)
    assert np.all(np.abs(_px(img2, cam, (-0.6, 0.6, -2)) - encode_srgb8(np.array([0.0, 64 / 255, 1.0]))) <= 1)


def test_dynamic_mesh_moves_in_the_image_after_update():
    scene = Scene()
    scene.add(_floor(half=3.0, y=-1.0))
    ball = scene.add(trimesh.creation.icosphere(subdivisions=2, radius=0.4), dynamic=True)
    field = _field(scene)
    cam = Camera.look_at((0, 1.5, 4), (0, -0.5, 0), (0, 1, 0), math.radians(50), 64, 48)
    before = render(field, cam)
    assert before.mesh_id[tuple(np.floor(cam.project([[0, 0, 0]])[0][::-1]).astype(int))] == ball
    pose = np.eye(4)
    pose[:3, 3] = (1.5, 0, 0)
    scene.set_pose(ball, pose)
    field.update()
    after = render(field, cam)
    assert after.mesh_id[tuple(np.floor(cam.project([[0, 0, 0]])[0][::-1]).astype(int))] != ball
    assert after.mesh_id[tuple(np.floor(cam.project([[1.5, 0, 0]])[0][::-1]).astype(int))] == ball


def test_bad_input_names_the_argument():
    scene, cam = _shadow_scene()
    field = _field(scene)
    with pytest.raises(ValueError, match="cam"):
        render(field, "camera")
    with pytest.raises(ValueError, match="field"):
        render(object(), cam)
    with pytest.raises(ValueError, match="reflections"):
        render(field, cam, reflections=-1)
    with pytest.raises(ValueError, match="ao_samples"):
        render(field, cam, ao_samples=1.5)
    with pytest.raises(ValueError, match="ao_directions"):
        render(field, cam, ao_samples=4, ao_directions="stored")
    with pytest.raises(ValueError, match="lights"):
        render(field, cam, lights=["sun"])
    with pytest.raises(ValueError, match="background"):
        render(field, cam, background=(2.0, 0, 0))
    with pytest.raises(ValueError, match="direction"):
        DirectionalLight((0, 0, 0))
    with pytest.raises(ValueError, match="intensity"):
        PointLight((0, 0, 0), intensity=-1)
    with pytest.raises(ValueError, match="reflectivity"):
        Material(reflectivity=1.5)
    with pytest.raises(ValueError, match="mesh_id"):
        set_material(scene, 99, reflectivity=0.5)


class _BruteForceField:
    """Every ray against every triangle: what any visibility field must answer."""

    def __init__(self, scene):
        self.scene = scene

    def cast_rays(self, origins, directions, *, t_min=0.0, t_max=np.inf):
        from vlfgl.bruteforce import cast_rays_bruteforce

        return cast_rays_bruteforce(self.scene, origins, directions, t_min, t_max)

    def occluded(self, origins, directions, *, t_min=0.0, t_max=np.inf):
        return np.isfinite(self.cast_rays(origins, directions, t_min=t_min, t_max=t_max).t)


def test_images_equal_brute_force_on_both_backends(backend):
    # The whole pipeline (primary, shadow, mirror and AO rays) through the field gives the
    # image that brute force gives, after the dynamic part has moved too.
    from vlfgl.builtin import demo_camera, demo_lights, demo_scene

    scene, _, animate = demo_scene(detail=0)
    field = VisibilityField(scene, level=2, resolution=32, backend=backend)
    animate(scene, 5, 24)
    field.update()
    cam = demo_camera(48, 36)
    kw = dict(lights=demo_lights(), shadows=True, reflections=1, ao_samples=4)
    ours = render(field, cam, **kw)
    ref = render(_BruteForceField(scene), cam, **kw)
    assert np.array_equal(ours.mask, ref.mask)
    assert np.allclose(ours.depth, ref.depth, rtol=1e-6, atol=0)
    # Exact ties (a ray through a shared edge) may name either triangle: allow a few pixels.
    assert (ours.mesh_id != ref.mesh_id).mean() <= 0.01
    assert (np.abs(ours.color.astype(int) - ref.color).max(axis=2) > 2).mean() <= 0.01


@pytest.mark.parametrize("shadows", [False, True])
def test_a_coarse_smooth_sphere_is_lit_where_pyrender_lights_it(shadows):
    """The shadow terminator: an 80-face icosphere shaded with its vertex normals, a point light
    from the side. pyrender lights every pixel whose interpolated normal faces the light; so
    must vlfgl, shadows on or off: no faceted dark band where the flat facets turn away from
    the light (the light tested against the shading normal; shadow rays from the point lifted
    towards the smooth surface, shading.shading_lift). The old code missed ~800 of ~8,500
    lit pixels either way."""
    from vlfgl.interop.pyrender import render_reference

    scene = Scene()
    scene.add(trimesh.creation.icosphere(subdivisions=1, radius=1.0))
    cam = Camera.look_at((0, 0, 4.0), (0, 0, 0), (0, 1, 0), math.radians(40), 240, 240)
    light = [PointLight((4.0, 2.0, 0.5), intensity=40.0)]
    ours = render(_field(scene), cam, lights=light, shadows=shadows).color
    ref, _ = render_reference(scene, cam, lights=light)
    lit_ours = ours.astype(int).sum(axis=2) > 45
    lit_ref = ref.astype(int).sum(axis=2) > 45
    assert lit_ref.sum() > 5000
    assert (lit_ours != lit_ref).sum() < 0.02 * lit_ref.sum(), (lit_ours != lit_ref).sum()


def test_shading_lift_reaches_the_sphere_a_facet_approximates():
    from vlfgl.shading import shading_lift

    # a facet of a unit sphere with the sphere's normals at its corners: its centre is lifted
    # outwards, towards the sphere; a flat triangle (all normals equal) is not lifted
    corners = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])
    bary = np.full((1, 3), 1.0 / 3.0)
    lift = shading_lift(corners, corners, bary)
    p = (bary @ corners[0])[0]
    assert np.linalg.norm(p + lift[0]) > np.linalg.norm(p) and np.linalg.norm(p + lift[0]) <= 1.0
    flat_n = np.tile(np.ones(3) / np.sqrt(3.0), (1, 3, 1))
    assert np.allclose(shading_lift(corners, flat_n, bary), 0.0)
    # at a corner the point is the corner itself: nothing to lift
    assert np.allclose(shading_lift(corners, corners, np.array([[1.0, 0.0, 0.0]])), 0.0)


def test_samples_per_pixel_soften_silhouettes_and_keep_the_centre_data():
    """More samples a pixel: pixels on a silhouette take values between object and background;
    pixels wholly inside or outside keep theirs; depth, normals and ids stay the pixel centre's."""
    scene = Scene()
    scene.add(trimesh.creation.icosphere(subdivisions=3, radius=1.0))
    cam = Camera.look_at((0, 0, 4.0), (0, 0, 0), (0, 1, 0), math.radians(40), 64, 64)
    lights = [AmbientLight(intensity=1.0)]
    field = _field(scene)
    one = render(field, cam, lights=lights)
    many = render(field, cam, lights=lights, samples_per_pixel=8)
    assert np.array_equal(one.depth, many.depth) and np.array_equal(one.mesh_id, many.mesh_id)
    assert np.array_equal(one.normal, many.normal)
    grey = many.color[..., 0].astype(int)
    inside, outside = one.color[..., 0].astype(int).max(), 0
    edge = (grey > outside + 5) & (grey < inside - 5)
    assert edge.sum() > 70, edge.sum()      # most of the rim's ~140 pixels (radius ~23 pixels)
    assert np.all(one.color[edge][:, 0] != grey[edge])
    # a pixel no sample hits keeps the exact background
    bg = render(field, cam, lights=lights, samples_per_pixel=4, background=(10, 20, 30)).color
    assert np.array_equal(bg[0, 0], [10, 20, 30])
    again = render(field, cam, lights=lights, samples_per_pixel=8).color
    assert np.array_equal(again, many.color)                         # seeded: reproducible
    with pytest.raises(ValueError, match="samples_per_pixel"):
        render(field, cam, samples_per_pixel=0)
    with pytest.raises(ValueError, match="subpixel"):
        cam.generate_rays(subpixel=[0.5, 0.5, 0.5])


def test_subpixel_samples_spread_over_the_pixel():
    from vlfgl.rendering import subpixel_samples

    pts = np.stack(subpixel_samples(1, 16, np.random.default_rng(0)))[:, 0]
    assert pts.shape == (15, 2) and np.all((pts >= 0) & (pts < 1))
    # every quarter of the pixel holds some of the first 15 points (low discrepancy)
    quarter = (pts[:, 0] >= 0.5).astype(int) * 2 + (pts[:, 1] >= 0.5)
    assert set(quarter.tolist()) == {0, 1, 2, 3}


def test_gif_keeps_smooth_gradients_without_bands(tmp_path):
    """A smooth gradient of far more than 256 colours: the GIF's dithering keeps the local mean
    colour (over 6 x 6 pixels; flat bands do not: imageio's plain GIF is 4x as far off), and
    the MP4 holds the frames."""
    from scipy.ndimage import uniform_filter

    from vlfgl.video import write_gif, write_mp4

    x = np.linspace(0.0, 1.0, 200)
    y = np.linspace(0.0, 1.0, 120)[:, None]
    frame = np.stack([np.tile(x, (120, 1)), np.broadcast_to(y, (120, 200)), np.tile(x, (120, 1)) * y], -1) * 255
    frames = np.stack([frame, frame[:, ::-1]]).astype(np.uint8)

    def local_error(images):
        a = uniform_filter(images[..., :3].astype(float), size=(1, 6, 6, 1))
        b = uniform_filter(frames.astype(float), size=(1, 6, 6, 1))
        return np.abs(a - b)[:, 6:-6, 6:-6].mean()

    gif = iio.imread(write_gif(tmp_path / "a.gif", frames, 10.0), index=None)
    assert gif.shape[:3] == (2, 120, 200)
    iio.imwrite(tmp_path / "plain.gif", frames, duration=100, loop=0)
    assert local_error(gif) < 0.6 < 1.2 < local_error(iio.imread(tmp_path / "plain.gif", index=None))
    import imageio.v2 as iio2

    write_mp4(tmp_path / "a.mp4", frames[:, :119, :199], 10.0)      # odd sizes are padded
    video = np.stack(iio2.mimread(tmp_path / "a.mp4", memtest=False))
    assert video.shape == (2, 120, 200, 3)
    with pytest.raises(ValueError, match="frames"):
        write_gif(tmp_path / "b.gif", np.zeros((0, 4, 4, 3), np.uint8), 10.0)


def test_cosine_hemisphere_is_cosine_weighted_and_low_grain():
    """The AO directions: cosine-weighted about each normal (mean cos = 2/3), and a point's k of
    them spread evenly: the share of them in a half-space through the normal (a wall beside the
    point) scatters from point to point far less than k independent samples would."""
    from vlfgl.rendering import cosine_hemisphere

    rng = np.random.default_rng(5)
    n = np.tile([[0.0, 1.0, 0.0]], (20_000, 1))
    for k in (8, 9, 16):
        d = cosine_hemisphere(n, k, rng).reshape(-1, k, 3)
        assert np.allclose(np.linalg.norm(d, axis=2), 1.0) and np.all(d[..., 1] >= 0)
        assert abs(d[..., 1].mean() - 2.0 / 3.0) < 0.005                  # E[cos] of a cosine lobe
        share = (d[..., 0] < 0).mean(axis=1)                                # per point
        assert abs(share.mean() - 0.5) < 0.01
        assert share.std() < 0.5 * np.sqrt(0.25 / k), (k, share.std())     # i.i.d.: sqrt(p (1 - p) / k)
