"""Per-BS layers stored as windows: offset + array, so memory grows with the area, not area x BS.

A base station traced over its own range (:mod:`ctmap.twin.sites`) has a path-gain layer that is
zero outside a window of the map. :class:`LayerStack` holds layer ``k`` of an ``[n, ny, nx]`` stack
as ``(iy0, ix0, array [wy, wx])``: the layer is the array inside rows ``iy0:iy0 + wy`` and columns
``ix0:ix0 + wx`` and exactly 0 elsewhere. A layer stored from a dense array keeps the bounding box of
its non-zero cells (an empty layer keeps a 0 x 0 window), so storing and reading back is exact.

It reads like the dense float32 stack where the twin's code reads one (``stack[k]`` a dense layer,
``stack[k, iy, ix]`` values, ``shape``, ``np.asarray(stack)``, ``==``, ``copy()``, ``stack[k] = layer``,
``stack[:] = 0``), while :meth:`LayerStack.window` lets the twin's
derived layers (best server, SINR, serving cell) combine the windows without a dense stack.
On disk (:mod:`ctmap.twin.store`) the windows are one flat float32 array and a ``[n, 4]`` table of
``iy0, ix0, wy, wx``.
"""

from __future__ import annotations

import numpy as np


class LayerStack:
    """``n`` layers of a ``[ny, nx]`` map, each stored as a window (see the module)."""

    __array_priority__ = 20  # ``ndarray == stack`` asks the stack

    def __init__(self, shape, windows):
        n, ny, nx = (int(v) for v in shape)
        self.shape = (n, ny, nx)
        if len(windows) != n:
            raise ValueError(f"a stack of {n} layers needs {n} windows, got {len(windows)}")
        self._w = []
        for iy0, ix0, a in windows:
            a = np.ascontiguousarray(a, dtype=np.float32)
            iy0, ix0 = int(iy0), int(ix0)
            if a.ndim != 2 or iy0 < 0 or ix0 < 0 or iy0 + a.shape[0] > ny or ix0 + a.shape[1] > nx:
                raise ValueError(f"window at ({iy0}, {ix0}) of shape {a.shape} does not fit a {ny} x {nx} map")
            self._w.append((iy0, ix0, a))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dense(cls, dense) -> "LayerStack":
        """Each layer of ``dense [n, ny, nx]`` cropped to the bounding box of its non-zero cells."""
        if isinstance(dense, LayerStack):
            return dense.copy()
        dense = np.asarray(dense, dtype=np.float32)
        if dense.ndim != 3:
            raise ValueError(f"a layer stack is [n, ny, nx], got shape {dense.shape}")
        return cls(dense.shape, [crop(layer) for layer in dense])

    @classmethod
    def from_flat(cls, shape, table, flat) -> "LayerStack":
        """The stack stored as :meth:`to_flat` wrote it."""
        table = np.asarray(table, np.int64).reshape(-1, 4)
        flat = np.asarray(flat, np.float32).ravel()
        sizes = table[:, 2] * table[:, 3]
        if (table < 0).any() or int(sizes.sum()) != flat.size:
            raise ValueError(f"window table ({int(sizes.sum())} values) does not match the data ({flat.size})")
        ends = np.cumsum(sizes)
        return cls(shape, [(y, x, flat[e - s:e].reshape(h, w)) for (y, x, h, w), s, e in zip(table, sizes, ends)])

    def to_flat(self) -> tuple[np.ndarray, np.ndarray]:
        """``(table [n, 4] int64: iy0, ix0, wy, wx; flat float32)``: what the store writes."""
        table = np.array([[y, x, *a.shape] for y, x, a in self._w], np.int64).reshape(-1, 4)
        flat = np.concatenate([a.ravel() for _, _, a in self._w]) if self._w else np.zeros(0, np.float32)
        return table, flat.astype(np.float32, copy=False)

    def copy(self) -> "LayerStack":
        return LayerStack(self.shape, [(y, x, a.copy()) for y, x, a in self._w])

    # ------------------------------------------------------------------ reading
    @property
    def ndim(self) -> int:
        return 3

    @property
    def dtype(self):
        return np.dtype(np.float32)

    @property
    def nbytes(self) -> int:
        """Bytes held by the windows (a dense stack would hold ``4 n ny nx``)."""
        return sum(a.nbytes for _, _, a in self._w)

    def __len__(self) -> int:
        return self.shape[0]

    def window(self, k: int) -> tuple[int, int, np.ndarray]:
        """``(iy0, ix0, array)`` of layer ``k`` (the array is the stored one: do not modify it)."""
        return self._w[k]

    def layer(self, k: int) -> np.ndarray:
        """Layer ``k`` as a dense float32 ``[ny, nx]`` array (a new array)."""
        out = np.zeros(self.shape[1:], np.float32)
        y, x, a = self._w[k]
        out[y:y + a.shape[0], x:x + a.shape[1]] = a
        return out

    def at(self, k: int, iy, ix) -> np.ndarray:
        """Values of layer ``k`` at cells ``(iy, ix)`` (ints or integer arrays), 0 outside its window."""
        y, x, a = self._w[k]
        iy, ix = np.asarray(iy), np.asarray(ix)
        ry, rx = iy - y, ix - x
        inside = (ry >= 0) & (ry < a.shape[0]) & (rx >= 0) & (rx < a.shape[1])
        out = np.zeros(np.broadcast(iy, ix).shape, np.float32)
        if inside.any():
            out[inside] = a[np.broadcast_to(ry, out.shape)[inside], np.broadcast_to(rx, out.shape)[inside]]
        return out

    def __getitem__(self, key):
        if isinstance(key, (int, np.integer)):
            return self.layer(int(key))
        if isinstance(key, tuple) and len(key) == 3 and isinstance(key[0], (int, np.integer)):
            return self.at(int(key[0]), key[1], key[2])
        return np.asarray(self)[key]

    def __array__(self, dtype=None, copy=None):
        out = np.zeros(self.shape, np.float32)
        for k, (y, x, a) in enumerate(self._w):
            out[k, y:y + a.shape[0], x:x + a.shape[1]] = a
        return out if dtype is None else out.astype(dtype, copy=False)

    def __eq__(self, other):
        if isinstance(other, LayerStack):
            if other.shape != self.shape:
                return False
            return np.asarray(self) == np.asarray(other)
        return np.asarray(self) == other

    __hash__ = None

    def equal(self, other) -> bool:
        """Whether ``other`` (a stack or a dense array) holds the same values, one layer at a time
        (no dense stack is built)."""
        if tuple(np.shape(other)) != self.shape:
            return False
        if not isinstance(other, LayerStack):
            other = LayerStack.from_dense(other)
        for k, ((y, x, a), (y2, x2, b)) in enumerate(zip(self._w, other._w)):
            same_window = (y, x, a.shape) == (y2, x2, b.shape)
            if not (np.array_equal(a, b) if same_window else np.array_equal(self.layer(k), other.layer(k))):
                return False
        return True

    # ------------------------------------------------------------------ writing
    def __setitem__(self, key, value):
        if isinstance(key, (int, np.integer)):
            layer = np.broadcast_to(np.asarray(value, np.float32), self.shape[1:])
            self._w[int(key)] = crop(layer)
            return
        if isinstance(key, slice) and key == slice(None) and np.ndim(value) == 0:
            self._w = [crop(np.full(self.shape[1:], float(value), np.float32)) for _ in range(self.shape[0])]
            return
        raise TypeError("a LayerStack is written a whole layer at a time (stack[k] = layer) or stack[:] = value")

    def __repr__(self) -> str:
        n, ny, nx = self.shape
        return f"LayerStack({n} layers of {ny} x {nx}, {self.nbytes / 1e6:.1f} MB in windows)"


def crop(layer: np.ndarray) -> tuple[int, int, np.ndarray]:
    """``(iy0, ix0, array)``: ``layer`` cropped to the bounding box of its non-zero cells."""
    layer = np.asarray(layer, np.float32)
    rows = np.flatnonzero(layer.any(axis=1))
    if not len(rows):
        return 0, 0, np.zeros((0, 0), np.float32)
    cols = np.flatnonzero(layer.any(axis=0))
    y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    return int(y0), int(x0), np.ascontiguousarray(layer[y0:y1, x0:x1])
