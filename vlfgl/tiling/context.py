"""Headless OpenGL 4.5 core contexts for the GL tiler: EGL first, OSMesa as the fallback.

Which path is used: the ``path`` argument, else the ``VLFGL_GL`` environment variable
(``egl``, ``osmesa`` or ``auto``), else ``auto`` (EGL, then OSMesa). EGL goes through moderngl's
own glcontext backend (Mesa llvmpipe here, the NVIDIA driver where there is one). OSMesa is
driven directly through ctypes (OSMesaCreateContextAttribs for a 4.5 core context, and
OSMesaGetProcAddress as moderngl's function loader), so it needs no PyOpenGL and cannot clash
with pyrender's pin of PyOpenGL 3.1.0.

One context per process and path is created on first use and kept; the tilers create and
release their own buffers and programs on it.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import threading

REQUIRED_GL = 450
PATHS = ("egl", "osmesa")
INSTALL_HINT = {
    "egl": "EGL + Mesa: `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1` "
           "(or an NVIDIA driver with its EGL vendor library)",
    "osmesa": "OSMesa: `apt-get install libosmesa6`",
}

_lock = threading.Lock()
_contexts: dict = {}


class GLUnavailable(RuntimeError):
    """No usable headless OpenGL 4.5 core context; the message says what to install."""


class _OSMesaLoader:
    """The loader object moderngl.create_context(context=...) expects, over an OSMesa context."""

    OSMESA_DEPTH_BITS = 0x30
    OSMESA_STENCIL_BITS = 0x31
    OSMESA_ACCUM_BITS = 0x32
    OSMESA_PROFILE = 0x33
    OSMESA_CORE_PROFILE = 0x34
    OSMESA_CONTEXT_MAJOR_VERSION = 0x36
    OSMESA_CONTEXT_MINOR_VERSION = 0x37
    OSMESA_FORMAT = 0x22
    OSMESA_RGBA = 0x1908
    GL_UNSIGNED_BYTE = 0x1401

    def __init__(self):
        name = ctypes.util.find_library("OSMesa") or "libOSMesa.so.8"
        try:
            lib = ctypes.CDLL(name)
        except OSError as exc:
            raise GLUnavailable(f"OSMesa library not found ({exc})") from None
        lib.OSMesaCreateContextAttribs.restype = ctypes.c_void_p
        lib.OSMesaCreateContextAttribs.argtypes = [ctypes.POINTER(ctypes.c_int), ctypes.c_void_p]
        lib.OSMesaMakeCurrent.restype = ctypes.c_ubyte
        lib.OSMesaMakeCurrent.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint,
                                          ctypes.c_int, ctypes.c_int]
        lib.OSMesaGetProcAddress.restype = ctypes.c_void_p
        lib.OSMesaGetProcAddress.argtypes = [ctypes.c_char_p]
        lib.OSMesaDestroyContext.argtypes = [ctypes.c_void_p]
        attribs = [self.OSMESA_FORMAT, self.OSMESA_RGBA, self.OSMESA_DEPTH_BITS, 0,
                   self.OSMESA_STENCIL_BITS, 0, self.OSMESA_ACCUM_BITS, 0,
                   self.OSMESA_PROFILE, self.OSMESA_CORE_PROFILE,
                   self.OSMESA_CONTEXT_MAJOR_VERSION, 4, self.OSMESA_CONTEXT_MINOR_VERSION, 5, 0]
        arr = (ctypes.c_int * len(attribs))(*attribs)
        handle = lib.OSMesaCreateContextAttribs(arr, None)
        if not handle:
            raise GLUnavailable("OSMesaCreateContextAttribs could not create a 4.5 core context")
        # The tiler draws into framebuffers of its own; the OSMesa surface is only for currency.
        self._surface = (ctypes.c_ubyte * (4 * 4 * 4))()
        if not lib.OSMesaMakeCurrent(handle, self._surface, self.GL_UNSIGNED_BYTE, 4, 4):
            lib.OSMesaDestroyContext(handle)
            raise GLUnavailable("OSMesaMakeCurrent failed")
        self._lib = lib
        self._handle = handle

    def load_opengl_function(self, name: str) -> int:
        return self._lib.OSMesaGetProcAddress(name.encode()) or 0

    def release(self) -> None:
        if self._handle:
            self._lib.OSMesaDestroyContext(self._handle)
            self._handle = None

    def __enter__(self):
        self._lib.OSMesaMakeCurrent(self._handle, self._surface, self.GL_UNSIGNED_BYTE, 4, 4)
        return self

    def __exit__(self, *exc):
        return False


def _create(path: str):
    import moderngl

    if path == "egl":
        try:
            return moderngl.create_context(standalone=True, backend="egl", require=REQUIRED_GL)
        except Exception as exc:
            raise GLUnavailable(f"EGL: {exc}") from None
    loader = _OSMesaLoader()
    try:
        return moderngl.create_context(context=loader, require=REQUIRED_GL)
    except Exception as exc:
        loader.release()
        raise GLUnavailable(f"OSMesa: {exc}") from None


def requested_path(path: str | None = None) -> str:
    path = (path or os.environ.get("VLFGL_GL") or "auto").lower()
    if path not in PATHS + ("auto",):
        raise ValueError(f"gl path: expected 'egl', 'osmesa' or 'auto', got {path!r} "
                         "(from the argument or VLFGL_GL)")
    return path


def get_context(path: str | None = None):
    """(moderngl.Context, path used): the process's shared headless 4.5 core context."""
    path = requested_path(path)
    order = PATHS if path == "auto" else (path,)
    errors = []
    with _lock:
        for p in order:
            if p in _contexts:
                return _contexts[p], p
            try:
                ctx = _create(p)
            except GLUnavailable as exc:
                errors.append(f"  - {exc}\n    to get it: {INSTALL_HINT[p]}")
                continue
            _contexts[p] = ctx
            return ctx, p
    raise GLUnavailable("no headless OpenGL 4.5 core context could be created "
                        f"(tried {', '.join(order)}):\n" + "\n".join(errors)
                        + "\nbackend='cpu' needs no OpenGL at all.")


def release_all() -> None:
    """Release the shared contexts (tests of resource hygiene; also run at interpreter exit)."""
    with _lock:
        for ctx in _contexts.values():
            try:
                ctx.release()
            except Exception:
                pass
        _contexts.clear()


import atexit  # noqa: E402  (registered after the definitions it calls)

atexit.register(release_all)
