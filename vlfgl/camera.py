"""Cameras in pyrender's convention (a pinhole, a parallel view), and the primary rays through
their pixels.

A :class:`Camera` is what pyrender's ``PerspectiveCamera`` plus a node pose is: a vertical field
of view, an image size (square pixels, so the aspect ratio is ``width / height``), a 4x4
camera-to-world pose whose camera looks down its own -Z axis with +Y up, and the near/far clip
distances measured along -Z.  Keeping the same convention means one pose renders the same image
in vlfgl and in pyrender, which is how vlfgl.compare checks vlfgl against a rasteriser.

Pixel (row j, column i), rows from the top, has its centre at normalised device coordinates
``x = 2 (i + 0.5) / W - 1``, ``y = 1 - 2 (j + 0.5) / H``, exactly where OpenGL samples a pixel.
"""
from __future__ import annotations

import math

import numpy as np

from ._linalg import box_corners, transform_rows

from ._validate import as_finite_array, as_float_rows, as_int_in_range, as_pose


def _vec3(name: str, value) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except Exception as exc:
        raise ValueError(f"{name}: cannot be read as a 3-vector ({exc})") from None
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected 3 numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: not finite ({arr.tolist()})")
    return arr


def _yfov(value) -> float:
    try:
        y = float(value)
    except Exception:
        raise ValueError(f"yfov: expected an angle in radians, got {value!r}") from None
    if not (0.0 < y < math.pi):
        raise ValueError(f"yfov: expected radians in (0, pi), got {value!r}")
    return y


class Camera:
    """A pinhole camera: ``Camera(yfov, width, height, pose, znear=0.05, zfar=None)``.

    yfov: vertical field of view in radians, in (0, pi).  width, height: image size in pixels.
    pose: 4x4 camera-to-world (the camera looks down its -Z axis, +Y is up); an affine pose with
    scale is allowed, as in pyrender, but it must be invertible.  znear, zfar: clip distances
    along -Z, as pyrender's (zfar=None: no far plane); rays only report hits whose depth lies in
    [znear, zfar], so that both renderers clip the same points.
    """

    def __init__(self, yfov, width, height, pose=None, znear: float = 0.05, zfar=None):
        self.yfov = _yfov(yfov)
        self.width = as_int_in_range("width", width, 1, 1 << 16)
        self.height = as_int_in_range("height", height, 1, 1 << 16)
        self.pose = pose
        try:
            zn = float(znear)
        except Exception:
            raise ValueError(f"znear: expected a positive number, got {znear!r}") from None
        if not (math.isfinite(zn) and zn >= 0.0):
            raise ValueError(f"znear: expected a finite number >= 0, got {znear!r}")
        self.znear = zn
        if zfar is None:
            self.zfar = None
        else:
            try:
                zf = float(zfar)
            except Exception:
                raise ValueError(f"zfar: expected a number or None, got {zfar!r}") from None
            if not (zf > zn):
                raise ValueError(f"zfar: must exceed znear ({zn}), got {zfar!r}")
            self.zfar = zf

    # -- pose ----------------------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        return self._pose

    @pose.setter
    def pose(self, value) -> None:
        p = as_pose("pose", value)
        if abs(np.linalg.det(p[:3, :3])) < 1e-12:
            raise ValueError("pose: the 3x3 part is singular, the camera has no orientation")
        self._pose = p
        self._inv = np.linalg.inv(p)

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def position(self) -> np.ndarray:
        return self._pose[:3, 3].copy()

    @property
    def forward(self) -> np.ndarray:
        """Unit world vector along the camera's -Z axis (the viewing direction)."""
        f = -self._pose[:3, 2]
        return f / np.linalg.norm(f)

    @property
    def xfov(self) -> float:
        return 2.0 * math.atan(math.tan(self.yfov / 2.0) * self.aspect)

    def __repr__(self) -> str:
        return (f"Camera(yfov={self.yfov:.4f}, width={self.width}, height={self.height}, "
                f"position={np.round(self.position, 4).tolist()}, znear={self.znear}, zfar={self.zfar})")

    # -- rays ----------------------------------------------------------------------------------
    def _ndc(self, subpixel=None):
        """(x, y) normalised device coordinates (H*W,) of every pixel's sample point, row-major
        from the top row: the pixel centre, or ``subpixel`` ((2,) or (H*W, 2): the point's
        (column, row) fraction inside its pixel, in [0, 1); 0.5, 0.5 is the centre)."""
        cols = np.arange(self.width, dtype=np.float64)
        rows = np.arange(self.height, dtype=np.float64)
        if subpixel is None:
            # a row of columns and a column of rows, broadcast (the same numbers as whole arrays)
            x = 2.0 * (cols + 0.5) / self.width - 1.0
            y = 1.0 - 2.0 * (rows + 0.5) / self.height
            shape = (self.height, self.width)
            return np.broadcast_to(x[None, :], shape).reshape(-1), np.broadcast_to(y[:, None], shape).reshape(-1)
        sp = np.asarray(subpixel, dtype=np.float64)
        if sp.shape not in ((2,), (self.height * self.width, 2)) or not np.all(np.isfinite(sp)):
            raise ValueError(f"subpixel: expected (2,) or ({self.height * self.width}, 2) finite fractions, "
                             f"got shape {sp.shape}")
        cols = np.tile(cols, self.height)
        rows = np.repeat(rows, self.width)
        fx, fy = (sp[0], sp[1]) if sp.ndim == 1 else (sp[:, 0], sp[:, 1])
        return 2.0 * (cols + fx) / self.width - 1.0, 1.0 - 2.0 * (rows + fy) / self.height

    def camera_directions(self, subpixel=None) -> np.ndarray:
        """(H*W, 3) camera-space directions (x, y, -1) through the pixel centres (or the points
        ``subpixel`` picks inside each pixel: see generate_rays), row-major from the top row.
        A point ``t * d`` on such a ray has depth exactly ``t``."""
        ty = math.tan(self.yfov / 2.0)
        x, y = self._ndc(subpixel)
        d = np.empty((self.height * self.width, 3))
        d[:, 0] = x * ty * self.aspect
        d[:, 1] = y * ty
        d[:, 2] = -1.0
        return d

    def generate_rays(self, normalize: bool = True, subpixel=None):
        """(origins (H*W, 3), directions (H*W, 3)) in world space through the pixel centres,
        row-major from the top row.  Directions are unit length unless ``normalize=False``, in
        which case the ray parameter of a hit equals its depth along -Z. ``subpixel``: the
        point inside each pixel the ray goes through instead of its centre, as (column, row)
        fractions in [0, 1): one (2,) for every pixel or (H*W, 2), a pixel each (jittered
        samples for anti-aliasing)."""
        d = transform_rows(self.camera_directions(subpixel), self._pose[:3, :3])
        if normalize:
            d /= np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
        o = np.broadcast_to(self._pose[:3, 3], d.shape).copy()
        return o, np.ascontiguousarray(d)

    def ray_window(self, directions):
        """(t_min, t_max) per ray so that only hits with depth in [znear, zfar] count.

        For a world direction ``d`` the depth of ``o + t d`` is ``t * depth_rate`` where
        ``depth_rate`` is the -Z component of ``d`` in camera coordinates.
        """
        d = as_float_rows("directions", directions)
        rate = -(d @ self._inv[2, :3])
        with np.errstate(divide="ignore"):
            t_min = np.where(rate > 0, self.znear / np.where(rate > 0, rate, 1.0), 0.0)
            if self.zfar is None:
                t_max = np.full(len(d), np.inf)
            else:
                t_max = np.where(rate > 0, self.zfar / np.where(rate > 0, rate, 1.0), 0.0)
        return t_min, t_max

    def depth_of(self, points) -> np.ndarray:
        """(N,) depth along the camera's -Z axis of world points (N, 3), as pyrender reports it."""
        p = as_float_rows("points", points)
        return -(p @ self._inv[2, :3] + self._inv[2, 3])

    def project(self, points) -> np.ndarray:
        """(N, 2) pixel coordinates (column, row; fractional, 0 at the image's top-left corner)
        of world points; points behind the camera give NaN."""
        p = as_float_rows("points", points)
        c = transform_rows(p, self._inv[:3, :3]) + self._inv[:3, 3]
        z = -c[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            ty = math.tan(self.yfov / 2.0)
            x = c[:, 0] / (z * ty * self.aspect)
            y = c[:, 1] / (z * ty)
            col = (x + 1.0) * 0.5 * self.width
            row = (1.0 - y) * 0.5 * self.height
        out = np.stack([col, row], axis=1)
        out[z <= 0] = np.nan
        return out

    def pixel_footprint(self, depth) -> np.ndarray:
        """World size of one pixel (vertically) at the given depth (footprint_model's a + b depth)."""
        a, b = self.footprint_model
        return a + b * np.asarray(depth, dtype=np.float64)

    # -- constructors --------------------------------------------------------------------------
    @classmethod
    def look_at(cls, eye, target, up=(0.0, 1.0, 0.0), yfov=math.radians(50.0), width=640,
                height=480, znear=None, zfar=None) -> "Camera":
        """A camera at ``eye`` looking at ``target`` with ``up`` roughly up in the image.

        znear=None picks 1e-3 of the eye-target distance (pyrender's 0.05 would clip a scene
        0.15 units tall seen from close by, and a fixed tiny value wastes depth precision)."""
        eye = _vec3("eye", eye)
        target = _vec3("target", target)
        up = _vec3("up", up)
        z = eye - target
        dist = np.linalg.norm(z)
        if dist == 0.0:
            raise ValueError("target: equals eye, the viewing direction is undefined")
        z /= dist
        x = np.cross(up, z)
        if np.linalg.norm(x) < 1e-9 * max(np.linalg.norm(up), 1e-300):
            raise ValueError("up: parallel to the viewing direction (or zero)")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
        if znear is None:
            znear = 1e-3 * dist
        return cls(yfov, width, height, pose, znear=znear, zfar=zfar)

    @classmethod
    def frame_bounds(cls, bounds, yfov=math.radians(50.0), width=640, height=480, **kwargs) -> "Camera":
        return frame_bounds(bounds, yfov, width, height, **kwargs)

    @classmethod
    def orthographic(cls, xmag, ymag, width=640, height=480, pose=None, znear: float = 0.05,
                     zfar=None) -> "OrthographicCamera":
        """A parallel view in pyrender's ``OrthographicCamera`` convention: the image spans
        [-xmag, xmag] x [-ymag, ymag] of the camera's x, y plane (its own units), every ray
        runs down -Z from that plane. See OrthographicCamera."""
        return OrthographicCamera(xmag, ymag, width, height, pose, znear=znear, zfar=zfar)

    @property
    def footprint_model(self) -> tuple[float, float]:
        """(a, b): a ray's pixel is a + b * (distance travelled) wide in the world (texture
        filtering): a pinhole's grows with the distance."""
        return 0.0, 2.0 * math.tan(self.yfov / 2.0) / self.height

    @classmethod
    def from_pyrender(cls, node_or_camera, pose=None, width=None, height=None) -> "Camera":
        """A Camera equal to a pyrender PerspectiveCamera or OrthographicCamera (or a
        pyrender.Node holding one; an OrthographicCamera for the latter).

        pose: camera-to-world; by default the node's matrix (its world pose when the node is a
        root of its scene; pass the world pose, e.g. ``scene.get_pose(node)``, otherwise).
        width, height: pyrender cameras carry no image size; when only one is given (or neither)
        the other follows from the camera's aspectRatio, and 640x480 is the default.
        """
        from .interop.pyrender import camera_from_pyrender

        return camera_from_pyrender(node_or_camera, pose, width, height)

    def to_pyrender(self):
        """The equivalent pyrender.PerspectiveCamera (OrthographicCamera for a parallel view;
        its pose is ``self.pose``)."""
        from .interop.pyrender import camera_to_pyrender

        return camera_to_pyrender(self)


def _magnification(name: str, value) -> float:
    try:
        m = float(value)
    except Exception:
        raise ValueError(f"{name}: expected a positive number, got {value!r}") from None
    if not (math.isfinite(m) and m > 0.0):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")
    return m


class OrthographicCamera(Camera):
    """A parallel view: ``OrthographicCamera(xmag, ymag, width, height, pose, znear=0.05,
    zfar=None)`` (or ``Camera.orthographic(...)``), pyrender's ``OrthographicCamera`` with a
    pose and an image size. Pixel (row j, column i) is the ray from the camera-space point
    (x, y, 0), x = xmag (2 (i + 0.5) / W - 1), y = ymag (1 - 2 (j + 0.5) / H), down -Z; its
    depth is measured along -Z from that plane, and hits count between znear and zfar, as
    pyrender clips them. Every ray has one direction: a field that stores it
    (``extra_directions=[cam.forward]``) answers them without a walk between tiles."""

    def __init__(self, xmag, ymag, width, height, pose=None, znear: float = 0.05, zfar=None):
        self.xmag = _magnification("xmag", xmag)
        self.ymag = _magnification("ymag", ymag)
        # the pinhole's checks for the rest; yfov has no meaning in a parallel view
        super().__init__(math.pi / 2.0, width, height, pose, znear=znear, zfar=zfar)
        self.yfov = None

    @property
    def xfov(self):
        return None

    def __repr__(self) -> str:
        return (f"OrthographicCamera(xmag={self.xmag:.4g}, ymag={self.ymag:.4g}, width={self.width}, "
                f"height={self.height}, position={np.round(self.position, 4).tolist()}, znear={self.znear}, "
                f"zfar={self.zfar})")

    def camera_points(self, subpixel=None) -> np.ndarray:
        """(H*W, 3) camera-space ray origins (x, y, 0) of the pixel centres (or of the points
        ``subpixel`` picks inside each pixel), row-major from the top row."""
        x, y = self._ndc(subpixel)
        p = np.zeros((self.height * self.width, 3))
        p[:, 0] = x * self.xmag
        p[:, 1] = y * self.ymag
        return p

    def camera_directions(self, subpixel=None) -> np.ndarray:
        """(H*W, 3) camera-space directions: (0, 0, -1) for every pixel."""
        d = np.zeros((self.height * self.width, 3))
        d[:, 2] = -1.0
        return d

    def generate_rays(self, normalize: bool = True, subpixel=None):
        """(origins (H*W, 3), directions (H*W, 3)) in world space; every direction is the
        camera's -Z axis (unit unless ``normalize=False``: then t is the depth). ``subpixel``
        as Camera.generate_rays: where inside each pixel its ray starts."""
        o = transform_rows(self.camera_points(subpixel), self._pose[:3, :3]) + self._pose[:3, 3]
        d = -self._pose[:3, 2].copy()
        if normalize:
            d /= np.linalg.norm(d)
        return np.ascontiguousarray(o), np.ascontiguousarray(np.broadcast_to(d, o.shape))

    def project(self, points) -> np.ndarray:
        """(N, 2) pixel coordinates (column, row) of world points; points behind the camera's
        plane give NaN."""
        p = as_float_rows("points", points)
        c = transform_rows(p, self._inv[:3, :3]) + self._inv[:3, 3]
        col = (c[:, 0] / self.xmag + 1.0) * 0.5 * self.width
        row = (1.0 - c[:, 1] / self.ymag) * 0.5 * self.height
        out = np.stack([col, row], axis=1)
        out[-c[:, 2] <= 0] = np.nan
        return out

    @property
    def footprint_model(self) -> tuple[float, float]:
        """A pixel is the same size at every depth (in the camera's units: a pose with scale
        scales it too)."""
        return 2.0 * self.ymag * float(np.linalg.norm(self._pose[:3, 1])) / self.height, 0.0

    @classmethod
    def frame_bounds(cls, bounds, direction=(0.55, 0.4, 1.0), width=640, height=480, up=(0.0, 1.0, 0.0),
                     margin=1.1) -> "OrthographicCamera":
        """A parallel view of the whole box ``bounds`` ((2, 3)) looking along -direction (from
        the box's centre towards the camera, as frame_bounds takes it), the box's projection
        inside the image with ``margin`` (>= 1) of border, the camera plane beyond the box."""
        b, width, height, margin, up, back, right, cam_up, centre, extent, rel = _framing(
            bounds, direction, width, height, up, margin)
        half_x = max(float(np.abs(rel @ right).max()), 1e-9 * extent)
        half_y = max(float(np.abs(rel @ cam_up).max()), 1e-9 * extent)
        aspect = width / height
        ymag = margin * max(half_y, half_x / aspect)
        # the camera plane a box's length beyond the nearest corner: nothing in the box is clipped
        dist = float((rel @ back).max()) + 0.5 * extent
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, cam_up, back, centre + back * dist
        return cls(ymag * aspect, ymag, width, height, pose, znear=0.25 * extent, zfar=None)


def _as_bounds(bounds) -> np.ndarray:
    b = as_finite_array("bounds", bounds, (2, 3), "shape (2, 3) (min corner, max corner)")
    if np.any(b[1] < b[0]):
        raise ValueError(f"bounds: max corner below min corner ({b.tolist()})")
    return b


def _framing(bounds, direction, width, height, up, margin):
    """What both framings check and derive: (bounds, width, height, margin, up, back: the unit
    direction from the box's centre towards the camera, right and cam_up: the camera's x and y
    axes as look_at builds them, centre, extent: the box's diagonal (1 for a point), rel: its
    corners less the centre). An up parallel to the direction is replaced by a sensible one."""
    b = _as_bounds(bounds)
    direction = _vec3("direction", direction)
    n = np.linalg.norm(direction)
    if n == 0.0:
        raise ValueError("direction: zero vector")
    margin = float(margin)
    if not margin >= 1.0:
        raise ValueError(f"margin: expected >= 1, got {margin}")
    width = as_int_in_range("width", width, 1, 1 << 16)
    height = as_int_in_range("height", height, 1, 1 << 16)
    up = _vec3("up", up)
    back = direction / n
    if np.linalg.norm(np.cross(up, back)) < 1e-9 * max(np.linalg.norm(up), 1e-300):
        up = np.array([0.0, 0.0, -1.0]) if abs(back[1]) > 0.5 else np.array([0.0, 1.0, 0.0])
    centre = b.mean(axis=0)
    extent = float(np.linalg.norm(b[1] - b[0])) or 1.0     # a single point: any distance frames it
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    cam_up = np.cross(back, right)
    return b, width, height, margin, up, back, right, cam_up, centre, extent, box_corners(b) - centre


def frame_bounds(bounds, yfov=math.radians(50.0), width=640, height=480,
                 direction=(0.55, 0.4, 1.0), up=(0.0, 1.0, 0.0), margin=1.1) -> Camera:
    """A camera that sees the whole of an axis-aligned box.

    bounds: (2, 3) min and max corners (e.g. ``scene.bounds()``).  direction: from the box's
    centre towards the eye (default: from the front, a little right and above, for +Y-up
    content such as glTF).  All eight corners of the box project inside the image, and
    ``margin`` (>= 1) scales the distance beyond the box's nearest corner plane to leave a
    border; znear sits halfway between the eye and that plane, so nothing in the box is clipped
    whatever its scale.
    """
    yfov = _yfov(yfov)
    b, width, height, margin, up, back, right, cam_up, centre, extent, rel = _framing(
        bounds, direction, width, height, up, margin)
    x, y, z = rel @ right, rel @ cam_up, rel @ back
    tan_y = math.tan(yfov / 2.0)
    tan_x = tan_y * width / height
    # Corner depth is dist - z; it stays inside the frustum when |x| <= tan_x (dist - z) and
    # |y| <= tan_y (dist - z).  The farthest such distance over the corners frames the box
    # (a box's projection is the hull of its corners'), then the margin widens the view.
    need = np.max(np.maximum(np.abs(x) / tan_x, np.abs(y) / tan_y) + z)
    nearest = float(np.max(z))            # every point of the box has depth >= dist - nearest
    dist = max(need, nearest + 1e-3 * extent)
    dist = nearest + margin * (dist - nearest)
    eye = centre + back * dist
    return Camera.look_at(eye, centre, up, yfov, width, height,
                          znear=0.5 * (dist - nearest), zfar=None)
