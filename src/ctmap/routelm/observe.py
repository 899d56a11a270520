"""What the route model sees of the twin around a waypoint: local observations of the signal map.

A route model that reads only coordinates must learn the whole radio map into its weights to know
that the bright street lies two blocks east. Instead, every waypoint the model reads carries an
*observation* of the twin around it, like a walker's view down the streets: for each of the eight
grid directions, the mean inverse-signal cost of the cells met walking straight that way for
``2, 4, .. 128`` cells (a building or the map's edge ends the walk, and every cell past that point
counts at the highest cost), the free run length itself, and the cost of the waypoint's own cell.
The cost is the planner's ``inverse-signal`` per-cell cost (:func:`ctmap.routing.objectives.inverse_signal_costs`)
divided by its maximum ``1/eps``, so 1 is a dead cell and a bright street is near 0; the route's
cost ``J`` is a sum of exactly these.

These are sensor readings, not plans: a fixed window of the map along straight lines, no search and
no cost-to-go. They are features of the twin, computed for every cell at once
(:func:`cell_features`), standardised over the walkable cells, and added to the embedding of each
waypoint's ``Y`` token by the model (:class:`ctmap.routelm.model.ObservingLM`), so sequences are no
longer than without them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..routing.objectives import INVERSE_EPS, inverse_signal_costs

DIRECTIONS = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))
DISTANCES = (2, 4, 8, 16, 32, 64, 128)  # steps along each direction
N_FEATURES = len(DIRECTIONS) * (len(DISTANCES) + 1) + 1


def cell_features(walkable: np.ndarray, rss_dbm: np.ndarray, standardise: bool = True) -> np.ndarray:
    """Observation of every cell (``ny x nx x N_FEATURES`` float32), standardised over walkable cells.

    Per direction of :data:`DIRECTIONS`: the mean normalised cost of the first ``d`` steps for each
    ``d`` in :data:`DISTANCES` (cells past a building or the edge cost 1), then the free run length
    (steps before the first blocked cell, at most the longest distance, over that distance); last,
    the cell's own normalised cost. ``standardise=False`` returns these raw values.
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
    feats[..., k] = cost
    if not standardise:
        return feats
    ref = feats[walk] if walk.any() else feats.reshape(-1, N_FEATURES)
    mean, std = ref.mean(axis=0), ref.std(axis=0)
    feats -= mean
    feats /= np.where(std > 1e-6, std, 1.0)
    return feats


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
