"""Lights: what a scene is lit by, as plain data (pyrender's units and conventions).

The renderer (vlfgl.rendering) and the pyrender reference (vlfgl.interop.pyrender) read them;
scenes such as the built-in one (vlfgl.builtin) come with them. ``check_lights`` validates a
user's list once for both.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera

def _rgb(name, value):
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or arr.min() < 0:
        raise ValueError(f"{name}: expected three non-negative numbers, got {value!r}")
    return arr


def _intensity(value):
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"intensity: expected a non-negative number, got {value!r}")
    return v


@dataclass
class PointLight:
    """Light from a point; irradiance ``color * intensity / distance**2`` (as pyrender)."""

    position: tuple
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 10.0

    def __post_init__(self):
        p = np.asarray(self.position, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"position: expected three finite numbers, got {self.position!r}")
        self.position = p
        self.color = _rgb("color", self.color)
        self.intensity = _intensity(self.intensity)


@dataclass
class DirectionalLight:
    """Parallel light travelling along ``direction`` (from the light into the scene), irradiance
    ``color * intensity`` (as pyrender's, whose light shines down its node's -Z axis)."""

    direction: tuple
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 3.0

    def __post_init__(self):
        d = np.asarray(self.direction, dtype=np.float64)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.any(d != 0):
            raise ValueError(f"direction: expected a non-zero finite 3-vector, got {self.direction!r}")
        self.direction = d / np.linalg.norm(d)
        self.color = _rgb("color", self.color)
        self.intensity = _intensity(self.intensity)


@dataclass
class AmbientLight:
    """Uniform light from everywhere: adds ``albedo * color * intensity`` (times the ambient
    occlusion factor when ``ao_samples > 0``)."""

    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 0.15

    def __post_init__(self):
        self.color = _rgb("color", self.color)
        self.intensity = _intensity(self.intensity)


def default_lights(scene, cam: Camera) -> list:
    """A headlight: a point light just above and left of the camera, bright enough to light the
    scene's centre at pyrender's usual irradiance of 3, plus a little ambient light.

    A point light (not a directional one) because a camera may sit inside a closed room, where a
    directional light's shadow rays would all be blocked by the walls.
    """
    b = scene.bounds()
    centre = b.mean(axis=0)
    dist = float(np.linalg.norm(centre - cam.position)) or 0.5 * float(np.linalg.norm(b[1] - b[0])) or 1.0
    up = cam.pose[:3, 1] / np.linalg.norm(cam.pose[:3, 1])
    right = cam.pose[:3, 0] / np.linalg.norm(cam.pose[:3, 0])
    # A small offset: enough for shadows to show beside objects, small enough that a camera
    # close under a ceiling does not put its light on the other side of it.
    pos = cam.position + (0.08 * up - 0.05 * right) * dist
    d_centre = max(float(np.linalg.norm(centre - pos)), 1e-12)
    return [PointLight(pos, intensity=3.0 * d_centre ** 2), AmbientLight(intensity=0.12)]


def check_lights(lights):
    lights = list(lights)
    for i, light in enumerate(lights):
        if not isinstance(light, (PointLight, DirectionalLight, AmbientLight)):
            raise ValueError(f"lights: item {i} is a {type(light).__name__}, expected PointLight, "
                             "DirectionalLight or AmbientLight")
    return lights
