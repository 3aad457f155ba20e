"""Reused work memory, output-array checks, and a row copy and a row division of the
scoring fast paths."""

from __future__ import annotations

import numpy as np

__all__ = ["ScratchBuffer", "check_out_array", "scratch_of", "kept", "copy_rows",
           "divide_by_row"]


class ScratchBuffer:
    """Grow-only float64 work memory reused from call to call.

    Temporaries of the size of a whole block (e.g. 1.3 MB for 1 s of 16 residual
    channels at 10 kHz) are mapped fresh by the allocator on many calls, and touching
    fresh pages costs more than the arithmetic on them (page faults, measured: 600-900
    per ``score()`` of the signal detector). A holder keeps one array, doubles it when a
    larger block comes and hands out views. It carries no state: a pickled or copied
    holder starts empty.
    """

    __slots__ = ("_buf",)

    def __init__(self) -> None:
        self._buf: np.ndarray | None = None

    def __reduce__(self):
        return (type(self), ())

    def get(self, size: int) -> np.ndarray:
        """A flat float64 view of ``size`` elements (contents undefined; valid until the
        next ``get``)."""
        size = int(size)
        if self._buf is None or self._buf.size < size:
            self._buf = np.empty(max(size, 2 * (0 if self._buf is None else self._buf.size)))
        return self._buf[:size]


def scratch_of(owner: object) -> ScratchBuffer:
    """The :class:`ScratchBuffer` of ``owner`` (its attribute ``_scratch``, created when
    absent, e.g. in an object unpickled from an older version)."""
    buf = owner.__dict__.get("_scratch")
    if buf is None:
        buf = owner._scratch = ScratchBuffer()
    return buf


def check_out_array(out, shape: tuple[int, ...]) -> np.ndarray:
    """``out`` if it is a C-contiguous float64 ndarray of ``shape``, else ValueError."""
    if (
        not isinstance(out, np.ndarray)
        or out.shape != tuple(shape)
        or out.dtype != np.float64
        or not out.flags.c_contiguous
    ):
        got = getattr(out, "shape", type(out).__name__)
        raise ValueError(f"out must be a C-contiguous float64 array of shape {tuple(shape)}, "
                         f"got {got}")
    return out


def kept(owner: object, name: str, key: tuple, compute):
    """``compute()``, kept in ``owner``'s attribute ``name`` (as ``(key, value)``) and
    returned again, the same object, while the next call's ``key`` matches: entry by entry
    the same object, or an equal Python float (a speed). For values derived from fitted
    arrays at one speed, kept from block to block and episode to episode; a refit gives
    new arrays, so a new value. A NaN never matches (computed anew)."""
    held = owner.__dict__.get(name)
    if held is not None and len(held[0]) == len(key) and all(
            a is b or (type(a) is float and a == b) for a, b in zip(held[0], key, strict=True)):
        return held[1]
    value = compute()
    setattr(owner, name, (key, value))
    return value


def copy_rows(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[...] = src`` for float64 arrays whose last axis is contiguous, the rows of
    that axis copied as single items (void items of its byte length): the same bytes,
    in half the time of numpy's loop over short rows of doubles (n = 8 or 16)."""
    item = np.dtype((np.void, src.shape[-1] * src.itemsize))
    try:
        d, s = dst.view(item), src.view(item)
    except ValueError:  # a layout the view does not cover
        np.copyto(dst, src)
        return
    np.copyto(d, s)


def divide_by_row(a: np.ndarray, row: np.ndarray, tile: int = 64) -> np.ndarray:
    """``a /= row`` in place for a C-contiguous (N, c) float64 array and a (c,) row;
    returns ``a``.

    The same divisions, bit for bit, with numpy's inner loop over ``tile`` rows at a
    time: for a narrow array (c = 8) the plain broadcast runs its inner loop over 8
    elements per row and costs twice as long (100 vs 50 us for 10 000 x 8, measured).
    """
    N, c = a.shape
    m = (N // tile) * tile
    if m and a.flags.c_contiguous:
        flat = a[:m].reshape(m // tile, tile * c)
        np.divide(flat, np.tile(row, tile), out=flat)
        if m < N:
            np.divide(a[m:], row, out=a[m:])
        return a
    return np.divide(a, row, out=a)
