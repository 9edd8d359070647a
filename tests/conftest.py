"""Fixtures shared by the correctness suite (see support/ for the builders and the compare)."""
import pytest

from support.gl import gl_unavailable_reason


@pytest.fixture(params=["cpu", "gl"])
def backend(request):
    """Both tile-list backends; "gl" skips with the GLUnavailable message when no context."""
    if request.param == "gl":
        reason = gl_unavailable_reason()
        if reason is not None:
            pytest.skip(f"GLUnavailable: {reason}")
    return request.param
