"""vlfgl against pyrender: the same scene, camera and lights through both; metrics and pictures.

Metrics (all over the image of ``cam``):

- ``mask_iou``: |A & B| / |A | B| of the pixels each renderer hit (depth > 0).
- ``depth_agreement``: the fraction of compared pixels whose depths agree.  Compared pixels are
  interior ones: hit by both renderers together with their whole 3x3 neighbourhood, and with no
  depth jump there.  With ``s`` the largest depth difference between the pixel and a 3x3
  neighbour (in either image): the change of depth across one pixel, i.e. the pixel's world
  footprint ``z * 2 tan(yfov/2) / H`` times the surface's depth slope.  A pixel is a jump, and
  skipped, when ``s > 0.05 z``; otherwise its depths agree when
  ``|z_vlfgl - z_pyrender| <= 0.002 z_pyrender + 0.5 s``.  The 0.2% covers the 24-bit depth
  buffer and its interpolation; ``0.5 s`` covers the two renderers sampling up to half a pixel
  apart (pyrender's multisampled depth comes from an off-centre sample when ``msaa=True``).
- ``psnr``: colour PSNR in dB over the whole image (``psnr_hit`` over the pixels both hit).
  Shading models differ (Blinn-Phong against pyrender's PBR), so PSNR is a report, not a test.

Outputs in ``out``: ``side_by_side.png`` (vlfgl | pyrender | difference: grey = 4x the colour
difference, red = hit by vlfgl only, blue = by pyrender only, yellow = depths disagree; each
panel captioned and the colours' legend below) and ``metrics.json``.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

JUMP_REL = 0.05
DEPTH_REL_TOL = 0.002
FOOTPRINT_FRACTION = 0.5


def _neighbourhood_max(a, fill):
    """Max over each pixel's 3x3 neighbourhood (pixels outside the image count as ``fill``)."""
    p = np.pad(a, 1, constant_values=fill)
    h, w = a.shape
    out = np.full(a.shape, -np.inf) if a.dtype.kind == "f" else np.zeros(a.shape, a.dtype)
    for dy in range(3):
        for dx in range(3):
            out = np.maximum(out, p[dy:dy + h, dx:dx + w])
    return out


def _neighbourhood_min(a, fill):
    return -_neighbourhood_max(-a, -fill) if a.dtype.kind == "f" else \
        ~_neighbourhood_max(~a, not fill)


def _max_step(z):
    """Largest |z(neighbour) - z| over the 3x3 neighbourhood (0 for a constant image)."""
    z = z.astype(np.float64)
    hi = _neighbourhood_max(z, -np.inf)
    lo = -_neighbourhood_max(-z, -np.inf)
    return np.maximum(hi - z, z - lo)


def depth_metrics(depth, ref_depth) -> dict:
    """Mask IoU and depth agreement of two depth images (0 = miss), as in the module docstring."""
    depth = np.asarray(depth, dtype=np.float64)
    ref = np.asarray(ref_depth, dtype=np.float64)
    if depth.shape != ref.shape or depth.ndim != 2:
        raise ValueError(f"ref_depth: expected shape {depth.shape}, got {ref.shape}")
    a, b = depth > 0, ref > 0
    union = int((a | b).sum())
    inter = int((a & b).sum())
    both = a & b
    interior = _neighbourhood_min(both, False)
    s = np.maximum(_max_step(np.where(both, depth, 0.0)), _max_step(np.where(both, ref, 0.0)))
    jump = s > JUMP_REL * ref
    compared = interior & ~jump
    dz = np.abs(depth - ref)
    agree = compared & (dz <= DEPTH_REL_TOL * ref + FOOTPRINT_FRACTION * s)
    rel = dz[both] / ref[both] if inter else np.zeros(0)
    n_cmp = int(compared.sum())
    return {
        "mask_iou": inter / union if union else 1.0,
        "depth_agreement": int(agree.sum()) / n_cmp if n_cmp else float("nan"),
        "pixels": int(depth.size),
        "hit_vlfgl": int(a.sum()),
        "hit_reference": int(b.sum()),
        "hit_vlfgl_only": int((a & ~b).sum()),
        "hit_reference_only": int((b & ~a).sum()),
        "depth_compared": n_cmp,
        "depth_skipped_jump": int((interior & jump).sum()),
        "depth_rel_error_median": float(np.median(rel)) if len(rel) else float("nan"),
        "depth_rel_error_p99": float(np.percentile(rel, 99)) if len(rel) else float("nan"),
        "_disagree": compared & ~agree,
    }


def psnr(a, b, mask=None) -> float:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if mask is not None:
        a, b = a[mask], b[mask]
    if a.size == 0:
        return float("nan")
    mse = float(np.mean((a - b) ** 2))
    return float("inf") if mse == 0 else 10.0 * math.log10(255.0 ** 2 / mse)


CAPTIONS = ("vlfgl", "pyrender", "|difference| x4")
LEGEND = (((255, 0, 0), "vlfgl only"), ((0, 96, 255), "pyrender only"), ((255, 255, 0), "depths disagree"))
STRIP = 16          # pixels of the caption strip above the panels and the legend below


def side_by_side(color, ref_color, depth, ref_depth, disagree=None, captions: bool = True) -> np.ndarray:
    """(H, 3W, 3) uint8: vlfgl | pyrender | difference (grey: the largest channel's |difference|
    x4; red: pixels only vlfgl hit, blue: only pyrender, yellow: both hit, depths disagree).
    With ``captions``, a strip above names each panel and one below is the colours' legend
    (H + 2 STRIP rows)."""
    diff = np.abs(color.astype(np.int32) - ref_color.astype(np.int32)).max(axis=2)
    d = np.repeat(np.clip(diff * 4, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)
    a, b = depth > 0, ref_depth > 0
    d[a & ~b] = LEGEND[0][0]
    d[b & ~a] = LEGEND[1][0]
    if disagree is not None:
        d[disagree] = LEGEND[2][0]
    panels = np.concatenate([color, ref_color, d], axis=1)
    if not captions:
        return panels
    return _with_captions(panels, color.shape[1])


def _with_captions(panels, width):
    from PIL import Image, ImageDraw, ImageFont

    h, w3 = panels.shape[:2]
    img = Image.new("RGB", (w3, h + 2 * STRIP), (24, 24, 24))
    img.paste(Image.fromarray(panels), (0, STRIP))
    draw = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    for k, text in enumerate(CAPTIONS):
        draw.text((k * width + 3, 2), text, fill=(235, 235, 235), font=font)
    x = 3
    for rgb, text in LEGEND:
        draw.rectangle([x, h + STRIP + 4, x + 8, h + STRIP + 12], fill=rgb)
        draw.text((x + 12, h + STRIP + 2), text, fill=(235, 235, 235), font=font)
        x += 12 + int(draw.textlength(text, font=font)) + 14
    return np.asarray(img)


def compare(scene, cam, field=None, *, lights=None, out=None, level=3, resolution="auto",
            backend="gl", shadows=False, background=(0.0, 0.0, 0.0), materials=None,
            msaa=False, verbose=True) -> dict:
    """Render ``scene`` through ``cam`` with vlfgl and with pyrender; return the metrics.

    field: a VisibilityField of ``scene`` (built here with level, resolution, backend if None).
    shadows: off by default because pyrender draws none, so that colours are comparable.
    out: a folder for side_by_side.png and metrics.json (nothing is written when None).
    """
    from .camera import Camera
    from .interop.pyrender import render_reference
    from .rendering import default_lights, render

    if not isinstance(cam, Camera):
        raise ValueError(f"cam: expected a vlfgl.Camera, got {type(cam).__name__}")
    timings = {}
    if field is None:
        from .field import VisibilityField

        t0 = time.perf_counter()
        field = VisibilityField(scene, level=level, resolution=resolution, backend=backend)
        timings["field_build"] = time.perf_counter() - t0
    elif field.scene is not scene:
        raise ValueError("field: built over a different scene than the one given")
    lights = default_lights(scene, cam) if lights is None else lights
    t0 = time.perf_counter()
    ours = render(field, cam, lights=lights, shadows=shadows, background=background, materials=materials)
    timings["vlfgl_render"] = time.perf_counter() - t0
    # pyrender last: it leaves its own GL context current, which must not sit under the
    # field's GL backend while that still has work to do.
    t0 = time.perf_counter()
    ref_color, ref_depth = render_reference(scene, cam, lights=lights, background=background,
                                            materials=materials, msaa=msaa)
    timings["pyrender_render"] = time.perf_counter() - t0

    m = depth_metrics(ours.depth, ref_depth)
    disagree = m.pop("_disagree")
    both = (ours.depth > 0) & (ref_depth > 0)
    m["psnr"] = psnr(ours.color, ref_color)
    m["psnr_hit"] = psnr(ours.color, ref_color, both)
    m["width"], m["height"], m["yfov"] = cam.width, cam.height, cam.yfov
    m["camera_pose"] = cam.pose.tolist()
    m["msaa"] = bool(msaa)
    m["timings"] = timings
    m["vlfgl_timings"] = ours.timings
    try:
        m["field"] = {k: v for k, v in field.stats().items() if isinstance(v, (int, float, str, bool, type(None)))}
    except Exception as exc:  # stats are a report; a failure there must not hide the metrics
        m["field"] = {"error": repr(exc)}
    if out is not None:
        import imageio.v3 as iio

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        iio.imwrite(out / "side_by_side.png", side_by_side(ours.color, ref_color, ours.depth, ref_depth, disagree))
        with open(out / "metrics.json", "w") as fh:
            json.dump(m, fh, indent=2, default=float)
        m["out"] = str(out)
    if verbose:
        print(f"vlfgl vs pyrender {cam.width}x{cam.height}: mask IoU {m['mask_iou']:.4f}, "
              f"depth agreement {m['depth_agreement']:.4f} over {m['depth_compared']} px, "
              f"PSNR {m['psnr_hit']:.2f} dB over the pixels both hit ({m['psnr']:.2f} over the whole image); vlfgl {timings['vlfgl_render']:.2f} s, "
              f"pyrender {timings['pyrender_render']:.2f} s"
              + (f" -> {m['out']}" if out is not None else ""))
    return m
