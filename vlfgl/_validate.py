"""Input checking shared by every public entry point.

Every check raises ``ValueError`` naming the argument and, for arrays of rows, the first
offending row, as the contract requires. Nothing here is silent: bad rows are never dropped.
"""
from __future__ import annotations

import contextlib
import warnings

import numba as nb
import numpy as np


def _first_bad_row(bad: np.ndarray) -> int:
    rows = bad.reshape(bad.shape[0], -1).any(axis=1)
    return int(np.flatnonzero(rows)[0])


def as_numeric_rows(name: str, value, width: int = 3, allow_empty: bool = True) -> np.ndarray:
    """``value`` as an (N, width) numeric array, not yet converted (no copy of a numpy input)."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name}: cannot be read as an array ({exc})") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name}: expected shape (N, {width}), got {arr.shape}")
    if not allow_empty and arr.shape[0] == 0:
        raise ValueError(f"{name}: expected at least one row, got none")
    return arr


def finite_float64(name: str, arr: np.ndarray, row_offset: int = 0) -> np.ndarray:
    """C-contiguous float64 copy of numeric rows, refusing NaN/inf (rows numbered from row_offset)."""
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        row = _first_bad_row(bad)
        raise ValueError(f"{name}: row {row + row_offset} is not finite ({arr[row].tolist()})")
    return arr


def as_float_rows(name: str, value, width: int = 3, allow_empty: bool = True) -> np.ndarray:
    """Return ``value`` as a C-contiguous (N, width) float64 array of finite numbers."""
    return finite_float64(name, as_numeric_rows(name, value, width, allow_empty))


def as_faces(name: str, value, n_vertices: int) -> np.ndarray:
    """Return faces as a C-contiguous (F, 3) int64 array indexing ``n_vertices`` vertices."""
    arr = np.asarray(value)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (F, 3), got {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if not np.issubdtype(arr.dtype, np.floating):
            raise ValueError(f"{name}: expected integer indices, got dtype {arr.dtype}")
        nonint = ~np.isfinite(arr) | (arr != np.round(arr))
        if nonint.any():
            row = _first_bad_row(nonint)
            raise ValueError(f"{name}: row {row} holds non-integer indices ({arr[row].tolist()})")
    arr = np.ascontiguousarray(arr, dtype=np.int64)
    bad = (arr < 0) | (arr >= n_vertices)
    if bad.any():
        row = _first_bad_row(bad)
        raise ValueError(
            f"{name}: row {row} indexes past the {n_vertices} vertices ({arr[row].tolist()})")
    return arr


def as_finite_array(name: str, value, shape: tuple, what: str) -> np.ndarray:
    """``value`` as a float64 array of exactly ``shape``, every entry finite."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except Exception as exc:
        raise ValueError(f"{name}: cannot be read as {what} ({exc})") from None
    if arr.shape != shape:
        raise ValueError(f"{name}: expected {what}, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        row = _first_bad_row(bad.reshape(shape[0], -1))
        raise ValueError(f"{name}: row {row} is not finite ({arr[row].tolist()})")
    return arr


def as_pose(name: str, value) -> np.ndarray:
    """Return a finite 4x4 float64 matrix whose last row is (0, 0, 0, 1)."""
    if value is None:
        return np.eye(4)
    arr = as_finite_array(name, value, (4, 4), "a 4x4 matrix")
    a, b, c, d = arr[3].tolist()        # (no np.allclose: poses are set per mover per frame)
    if not (abs(a) <= 1e-12 and abs(b) <= 1e-12 and abs(c) <= 1e-12 and abs(d - 1.0) <= 1e-12):
        raise ValueError(f"{name}: row 3 must be (0, 0, 0, 1) for a rigid or affine pose, got {arr[3].tolist()}")
    return np.ascontiguousarray(arr)


class RayBatch:
    """Rays checked for shape up front and converted chunk by chunk, so that a batch of tens of
    millions of rays never needs a float64 copy of itself (row numbers in errors stay global)."""

    def __init__(self, origins, directions, t_min, t_max):
        self._o = as_numeric_rows("origins", origins)
        self._d = as_numeric_rows("directions", directions)
        if self._o.shape[0] != self._d.shape[0]:
            raise ValueError(f"directions: expected {self._o.shape[0]} rows to match origins, "
                             f"got {self._d.shape[0]}")
        self.n = self._o.shape[0]
        self._lo = _window_raw("t_min", t_min, self.n)
        self._hi = _window_raw("t_max", t_max, self.n)

    def chunk(self, a: int, b: int):
        """float64 (origins, directions, t_min, t_max) of rows [a, b), validated."""
        return self.chunk_with_shared(a, b)[:4]

    def chunk_with_shared(self, a: int, b: int):
        """chunk(a, b) and, found by the same pass, whether every ray of it has the same
        direction, t_min, t_max (each bit for bit; False for no rays): a sun's rays and an
        orthographic view's share one direction, and a window given as a number is every ray's."""
        o = np.ascontiguousarray(self._o[a:b], dtype=np.float64)
        d = np.ascontiguousarray(self._d[a:b], dtype=np.float64)
        lo = _window_chunk(self._lo, a, b)
        hi = _window_chunk(self._hi, a, b)
        # one parallel pass finds whether any row is bad; only then are the rows flagged, and
        # the message worked out
        bad, same_d, same_lo, same_hi = _check_rays(o, d, lo, hi)
        if bad:
            flags = np.empty(b - a, np.uint8)
            _flag_bad_rays(o, d, lo, hi, flags)
            _raise_first_bad(o, d, lo, hi, flags, a)
        return o, d, lo, hi, (same_d, same_lo, same_hi)


BAD_ORIGIN, BAD_DIRECTION, ZERO_DIRECTION, NAN_T_MIN, NAN_T_MAX, EMPTY_WINDOW = 1, 2, 4, 8, 16, 32
_EXPONENT = np.int64(0x7FF0000000000000)     # a float64's exponent bits: all set for inf and NaN alone
_MAGNITUDE = np.int64(0x7FFFFFFFFFFFFFFF)    # every bit but the sign: 0 for +0.0 and -0.0 alone


@nb.njit(parallel=True, cache=True)
def _check_rays(o, d, lo, hi):
    """(whether any ray is bad, as _flag_bad_rays would flag it; whether every row of d, of lo,
    of hi equals the first bit for bit: False for no rays). _flag_bad_rays' tests on the floats'
    bits, without a branch or a flag a ray: the pass every query makes over its rays, where
    _flag_bad_rays is left the rows' flags of a batch known to hold a bad one."""
    n = o.shape[0]
    if n == 0:
        return False, False, False, False
    o_bits, d_bits, lo_bits, hi_bits = o.view(np.int64), d.view(np.int64), lo.view(np.int64), hi.view(np.int64)
    d0, d1, d2, lo0, hi0 = d_bits[0, 0], d_bits[0, 1], d_bits[0, 2], lo_bits[0], hi_bits[0]
    n_bad = 0
    d_differ = 0
    lo_differ = 0
    hi_differ = 0
    for r in nb.prange(n):
        a0, a1, a2 = o_bits[r, 0], o_bits[r, 1], o_bits[r, 2]
        b0, b1, b2 = d_bits[r, 0], d_bits[r, 1], d_bits[r, 2]
        not_finite = (((a0 & _EXPONENT) == _EXPONENT) | ((a1 & _EXPONENT) == _EXPONENT)
                      | ((a2 & _EXPONENT) == _EXPONENT) | ((b0 & _EXPONENT) == _EXPONENT)
                      | ((b1 & _EXPONENT) == _EXPONENT) | ((b2 & _EXPONENT) == _EXPONENT))
        zero = ((b0 | b1 | b2) & _MAGNITUDE) == 0
        # a NaN at either end fails the comparison as t_min > t_max does
        bad_window = not (lo[r] <= hi[r])
        n_bad += not_finite | zero | bad_window
        d_differ += (b0 != d0) | (b1 != d1) | (b2 != d2)
        lo_differ += lo_bits[r] != lo0
        hi_differ += hi_bits[r] != hi0
    return n_bad > 0, d_differ == 0, lo_differ == 0, hi_differ == 0


@nb.njit(parallel=True, cache=True)
def _flag_bad_rays(o, d, lo, hi, flags):
    """flags[r] = the BAD_* bits of ray r (the rows behind _check_rays' verdict); returns
    (whether any ray is bad, whether every row of d, of lo, of hi equals the first bit for bit:
    False for no rays)."""
    n_bad = 0
    n = o.shape[0]
    if n == 0:
        return False, False, False, False
    d_bits, lo_bits, hi_bits = d.view(np.int64), lo.view(np.int64), hi.view(np.int64)
    d0, d1, d2, lo0, hi0 = d_bits[0, 0], d_bits[0, 1], d_bits[0, 2], lo_bits[0], hi_bits[0]
    d_differ = 0
    lo_differ = 0
    hi_differ = 0
    for r in nb.prange(n):
        f = 0
        if not (np.isfinite(o[r, 0]) and np.isfinite(o[r, 1]) and np.isfinite(o[r, 2])):
            f |= BAD_ORIGIN
        if not (np.isfinite(d[r, 0]) and np.isfinite(d[r, 1]) and np.isfinite(d[r, 2])):
            f |= BAD_DIRECTION
        elif d[r, 0] == 0.0 and d[r, 1] == 0.0 and d[r, 2] == 0.0:
            f |= ZERO_DIRECTION
        if np.isnan(lo[r]):
            f |= NAN_T_MIN
        if np.isnan(hi[r]):
            f |= NAN_T_MAX
        if lo[r] > hi[r]:
            f |= EMPTY_WINDOW
        flags[r] = f
        n_bad += f != 0
        d_differ += (d_bits[r, 0] != d0) | (d_bits[r, 1] != d1) | (d_bits[r, 2] != d2)
        lo_differ += lo_bits[r] != lo0
        hi_differ += hi_bits[r] != hi0
    return n_bad > 0, d_differ == 0, lo_differ == 0, hi_differ == 0


def _raise_first_bad(o, d, lo, hi, flags, offset):
    """The ValueError for the first bad row, checked argument by argument in the contract's order."""
    for bit, name, why in ((BAD_ORIGIN, "origins", "is not finite"), (BAD_DIRECTION, "directions", "is not finite"),
                           (ZERO_DIRECTION, "directions", "has zero length"), (NAN_T_MIN, "t_min", "is NaN"),
                           (NAN_T_MAX, "t_max", "is NaN"), (EMPTY_WINDOW, "t_min", "is greater than t_max")):
        rows = np.flatnonzero(flags & bit)
        if len(rows) == 0:
            continue
        row = int(rows[0])
        if bit in (BAD_ORIGIN, BAD_DIRECTION):
            arr = o if bit == BAD_ORIGIN else d
            raise ValueError(f"{name}: row {row + offset} {why} ({arr[row].tolist()})")
        if bit == EMPTY_WINDOW:
            raise ValueError(f"t_min: row {row + offset} is greater than t_max ({lo[row]} > {hi[row]})")
        raise ValueError(f"{name}: row {row + offset} {why}")
    raise AssertionError("a ray was flagged bad without a reason")


def _window_raw(name: str, value, n: int):
    arr = np.asarray(value)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name}: expected a number or an array of numbers, got dtype {arr.dtype}")
    if arr.ndim != 0 and arr.shape != (n,):
        raise ValueError(f"{name}: expected a scalar or shape ({n},), got {arr.shape}")
    return arr


def _window_chunk(arr: np.ndarray, a: int, b: int) -> np.ndarray:
    if arr.ndim == 0:
        return np.full(b - a, float(arr))
    return np.ascontiguousarray(arr[a:b], dtype=np.float64)


def rays_from_one_point(directions, t_min, t_max):
    """float64 (directions, t_min, t_max) of rays that all leave one point (checked by the
    caller): RayBatch's checks and messages without a row of origins to copy."""
    d = np.ascontiguousarray(as_numeric_rows("directions", directions), dtype=np.float64)
    n = d.shape[0]
    lo = _window_chunk(_window_raw("t_min", t_min, n), 0, n)
    hi = _window_chunk(_window_raw("t_max", t_max, n), 0, n)
    # the directions stand in for the origins in the one pass: their origin bits are dropped
    if _check_rays(d, d, lo, hi)[0]:
        flags = np.empty(n, np.uint8)
        _flag_bad_rays(d, d, lo, hi, flags)
        flags &= np.uint8(~BAD_ORIGIN & 0xFF)
        if flags.any():
            _raise_first_bad(d, d, lo, hi, flags, 0)
    return d, lo, hi


def as_rays(origins, directions, t_min, t_max):
    """Validate a whole batch of rays; returns float64 (origins, directions, t_min, t_max)."""
    batch = RayBatch(origins, directions, t_min, t_max)
    return batch.chunk(0, batch.n)


def as_int_in_range(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer in [{lo}, {hi}], got {value!r}")
    if not lo <= int(value) <= hi:
        raise ValueError(f"{name}: expected an integer in [{lo}, {hi}], got {value}")
    return int(value)


def positional_window(query: str, window: tuple, order: tuple, t_min, t_max):
    """(t_min, t_max) of a query that takes them by keyword, from ``window``: the values its
    older signature took by position, in ``order``, honoured with a DeprecationWarning."""
    if not window:
        return t_min, t_max
    if len(window) > len(order):
        raise TypeError(f"{query}() takes origins, directions and at most {len(order)} more by position "
                        f"({len(window)} given); pass t_min=, t_max= by keyword")
    warnings.warn(f"pass t_min= / t_max= to {query}() by keyword: by position ({', '.join(order[:len(window)])}) "
                  f"they are deprecated", DeprecationWarning, stacklevel=3)
    given = dict(zip(order, window))
    return given.get("t_min", t_min), given.get("t_max", t_max)


@contextlib.contextmanager
def renamed_arguments(names: dict):
    """Re-raise a ValueError that names one of vlfgl's arguments (its message starts "name:")
    with the caller's name for it: a facade's users passed ``rays``, not ``origins``."""
    try:
        yield
    except ValueError as e:
        msg = str(e)
        for ours, theirs in names.items():
            if msg.startswith(ours + ":"):
                raise ValueError(theirs + msg[len(ours):]) from None
        raise
