"""What the route model sees of the twin around a waypoint: local observations of the signal map.

A route model that reads only coordinates must learn the whole radio map into its weights to know
that the bright street lies two blocks east. Instead, every waypoint the model reads carries an
*observation* of the twin around it, like a walker's view down the streets: for each of the eight
grid directions, the mean inverse-signal cost of the cells met walking straight that way for
``2, 4, .. 128`` cells (a building or the map's edge ends the walk, and every cell past that point
counts at the highest cost) and the free run length itself; then a coarse view of the map, the
mean cost of the walkable cells in the block of side ``8, 16, .. 128`` cells centred on the
waypoint and in the eight blocks next to it (so a bright street behind a building, or the bright
area round a base station 200 m away, is in sight); last, the cost of the waypoint's own cell.
The cost is the planner's ``inverse-signal`` per-cell cost (:func:`ctmap.routing.objectives.inverse_signal_costs`)
divided by its maximum ``1/eps``, so 1 is a dead cell and a bright street is near 0; the route's
cost ``J`` is a sum of exactly these.

These are readings of the map, not plans: straight lines and block averages of the cost, no
search and no cost-to-go. They are features of the twin, computed for every cell at once
(:func:`cell_features`), standardised over the walkable cells, and added to the embedding of each
waypoint's ``Y`` token by the model (:class:`ObservingLM`), so sequences are no longer than
without them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from scipy import ndimage

from ..routing.objectives import INVERSE_EPS, inverse_signal_costs

DIRECTIONS = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))
DISTANCES = (2, 4, 8, 16, 32, 64, 128)  # steps along each direction
SCALES = (8, 16, 32, 64, 128)  # sides of the map blocks (cells) around the cell
VERSION = 2  # of the features (in a model's configuration: a model reads the features it was trained on)
N_FEATURES = len(DIRECTIONS) * (len(DISTANCES) + 1) + len(SCALES) * (len(DIRECTIONS) + 1) + 1


def cell_features(walkable: np.ndarray, rss_dbm: np.ndarray, standardise: bool = True) -> np.ndarray:
    """Observation of every cell (``ny x nx x N_FEATURES`` float32), standardised over walkable cells.

    Per direction of :data:`DIRECTIONS`: the mean normalised cost of the first ``d`` steps for each
    ``d`` in :data:`DISTANCES` (cells past a building or the edge cost 1), then the free run length
    (steps before the first blocked cell, at most the longest distance, over that distance); then,
    per side of :data:`SCALES`, the block means of :func:`_block_features`; last, the cell's own
    normalised cost. ``standardise=False`` returns these raw values.
    """
    walk = np.asarray(walkable, bool)
    ny, nx = walk.shape
    cost = (inverse_signal_costs(rss_dbm, walk) * INVERSE_EPS).astype(np.float32)  # (0, 1]
    cost[~walk] = 1.0
    far = DISTANCES[-1]
    pad_c = np.ones((ny + 2 * far, nx + 2 * far), np.float32)
    pad_c[far:far + ny, far:far + nx] = cost
    pad_w = np.zeros(pad_c.shape, bool)
    pad_w[far:far + ny, far:far + nx] = walk
    feats = np.empty((ny, nx, N_FEATURES), np.float32)
    k = 0
    for dx, dy in DIRECTIONS:
        alive = np.ones((ny, nx), bool)
        total = np.zeros((ny, nx), np.float32)
        run = np.zeros((ny, nx), np.float32)
        for s in range(1, far + 1):
            ys, xs = far + s * dy, far + s * dx
            alive &= pad_w[ys:ys + ny, xs:xs + nx]
            total += np.where(alive, pad_c[ys:ys + ny, xs:xs + nx], 1.0)
            run += alive
            if s in DISTANCES:
                feats[..., k] = total / s
                k += 1
        feats[..., k] = run / far
        k += 1
    k = _block_features(cost, walk, feats, k)
    feats[..., k] = cost
    if not standardise:
        return feats
    ref = feats[walk] if walk.any() else feats.reshape(-1, N_FEATURES)
    mean, std = ref.mean(axis=0), ref.std(axis=0)
    feats -= mean
    feats /= np.where(std > 1e-6, std, 1.0)
    return feats


def _block_features(cost: np.ndarray, walk: np.ndarray, feats: np.ndarray, k: int) -> int:
    """Coarse view: for each side ``s`` of :data:`SCALES`, the mean cost of the walkable cells of the
    ``s x s`` block centred on the cell and of the eight blocks next to it (offset ``s`` along each
    direction); cells off the map are not walkable, and a block with no walkable cell costs 1.
    Written from column ``k`` of ``feats``; returns the next free column."""
    ny, nx = walk.shape
    for side in SCALES:
        w = np.zeros((ny + 2 * side, nx + 2 * side), np.float32)
        w[side:side + ny, side:side + nx] = walk
        c = np.zeros_like(w)
        c[side:side + ny, side:side + nx] = np.where(walk, cost, 0.0)
        num = ndimage.uniform_filter(c, side, mode="constant")
        den = ndimage.uniform_filter(w, side, mode="constant")
        pad = np.where(den > 0.5 / side**2, num / np.maximum(den, 1e-9), 1.0).astype(np.float32)
        for dx, dy in ((0, 0),) + DIRECTIONS:
            feats[..., k] = pad[side + dy * side:side + dy * side + ny, side + dx * side:side + dx * side + nx]
            k += 1
    return k


class ObservingLM(torch.nn.Module):
    """A causal LM whose ``Y`` tokens carry the observation of their cell.

    Wherever an ``X<ix>`` token is directly followed by ``Y<iy>`` (a waypoint, the start or the
    destination of the query), a learned linear map of the cell's features (:func:`cell_features`)
    is added to the ``Y`` token's embedding. The features are a buffer set from the twin
    (:meth:`set_features`), not weights: the model reads whichever twin it is given, so a live
    update of the twin changes what it sees. Forward arguments are those of the wrapped model.
    """

    def __init__(self, lm, x0: int, y0: int, r0: int, nx: int, ny: int):
        super().__init__()
        self.lm = lm
        self.x0, self.y0, self.r0 = int(x0), int(y0), int(r0)
        self.proj = torch.nn.Linear(N_FEATURES, lm.config.n_embd, bias=False)
        torch.nn.init.normal_(self.proj.weight, std=0.02)
        self.shape = (int(ny), int(nx), N_FEATURES)
        self.register_buffer("feats", None, persistent=False)

    @property
    def config(self):
        return self.lm.config

    def set_features(self, feats: np.ndarray) -> None:
        """Use ``feats`` (``ny x nx x N_FEATURES``, :func:`cell_features`) from now on."""
        if tuple(feats.shape) != self.shape:
            raise ValueError(f"features of shape {feats.shape}, the model reads {self.shape}")
        self.feats = torch.from_numpy(np.ascontiguousarray(feats, np.float32))

    def forward(self, input_ids, **kwargs):
        if self.feats is None:
            raise RuntimeError("the observing model has no features yet: set_features(cell_features(twin))")
        emb = self.lm.transformer.wte(input_ids)
        prev = torch.nn.functional.pad(input_ids[:, :-1], (1, 0), value=-1)
        is_y = (input_ids >= self.y0) & (input_ids < self.r0) & (prev >= self.x0) & (prev < self.y0)
        if bool(is_y.any()):
            seen = self.proj(self.feats[input_ids[is_y] - self.y0, prev[is_y] - self.x0])
            add = torch.zeros_like(emb)
            add[is_y] = seen.to(emb.dtype)
            emb = emb + add
        return self.lm(inputs_embeds=emb, **kwargs)

    def save_pretrained(self, path) -> None:
        """The wrapped model's files plus ``observe.pt`` (the projection) in ``path``."""
        self.lm.save_pretrained(path)
        torch.save(self.proj.state_dict(), Path(path) / "observe.pt")

    def load_projection(self, path) -> None:
        self.proj.load_state_dict(torch.load(Path(path) / "observe.pt", weights_only=True))
