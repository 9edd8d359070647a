"""Whether this machine has a headless GL 4.5 context, and the skip that says why not."""
from __future__ import annotations

import functools


@functools.lru_cache(maxsize=None)
def gl_unavailable_reason(path=None):
    """None when a GL 4.5 context can be created, else the GLUnavailable message."""
    from vlfgl.tiling.context import GLUnavailable, get_context

    try:
        get_context(path)
    except GLUnavailable as exc:
        return str(exc)
    return None


def skip_unless_gl(backend="gl", path=None):
    import pytest

    if backend == "gl":
        reason = gl_unavailable_reason(path)
        if reason is not None:
            pytest.skip(f"GLUnavailable: {reason}")
