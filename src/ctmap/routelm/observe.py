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

from ..errors import InvalidInput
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


def offset_features(values: np.ndarray) -> np.ndarray:
    """Features of signed offsets in cells (``len(values) x N_OFFSET``, float32): the offset over
    128, its sign, ``log(1 + |d|)`` over ``log(1025)`` and sines/cosines over periods 8 .. 2048 cells.

    A smooth function of the value, the same for every twin: an offset the training routes never
    took (a twin wider than the training one) still reads as "far east", not as an untrained token.
    """
    d = np.asarray(values, np.float64)[:, None]
    periods = np.geomspace(8.0, 2048.0, 8)[None, :]
    ang = 2 * np.pi * d / periods
    feats = np.concatenate([d / 128.0, np.sign(d), np.log1p(np.abs(d)) / np.log(1025.0), np.sin(ang), np.cos(ang)],
                           axis=1)
    return feats.astype(np.float32)


N_OFFSET = 3 + 2 * 8

MOVE_WIDTH = 32  # width of a move's view (:meth:`ObservingLM.move_scores`)
N_MOVE_SCALARS = 7


def move_sight_offsets(moves: np.ndarray) -> np.ndarray:
    """The cells a move must find walkable to be a legal step (``n_moves x L x 2`` offsets, int64).

    For each move ``(dx, dy)`` of ``moves``: the cells of its :func:`~ctmap.routing.geometry.bresenham`
    line and, for each diagonal step of it, the two side cells the corner rule checks (exactly what
    :func:`~ctmap.routing.geometry.validate_cells` asks of one segment), padded with ``(0, 0)``, the
    waypoint itself. A move is in sight when all its cells are walkable and on the map.
    """
    from ..routing.geometry import bresenham

    rows = []
    for dx, dy in np.asarray(moves):
        line = bresenham(0, 0, int(dx), int(dy))
        cells = [tuple(c) for c in line]
        for a, b in zip(line[:-1], line[1:]):
            if a[0] != b[0] and a[1] != b[1]:
                cells += [(int(b[0]), int(a[1])), (int(a[0]), int(b[1]))]
        rows.append(sorted(set(cells)))
    width = max(len(r) for r in rows)
    out = np.zeros((len(rows), width, 2), np.int64)
    for k, r in enumerate(rows):
        out[k, :len(r)] = r
    return out


class ObservingLM(torch.nn.Module):
    """A causal LM whose ``Y`` tokens carry the observation of their cell.

    Wherever an ``X<ix>`` token is directly followed by ``Y<iy>`` (a waypoint, the start or the
    destination of the query), a learned linear map of the cell's features (:func:`cell_features`)
    is added to the ``Y`` token's embedding. The features are a buffer set from the twin
    (:meth:`set_features`), not weights: the model reads whichever twin it is given, so a live
    update of the twin changes what it sees. Forward arguments are those of the wrapped model.

    ``agnostic``: the model's inputs say nothing of absolute position, so it reads any twin (of at
    most the tokenizer's span): every ``X`` token has one learned embedding and every ``Y`` token
    another (plus the observation of its cell), and the offsets to the goal (``DX``, ``DY``) are
    embedded as learned linear maps of :func:`offset_features`, not one vector per value. The
    coordinate tokens stay in the sequence only to say which cell is observed and where the moves
    lead; the model learns no map of its training twin's coordinates.

    ``sight``: each waypoint also sees which of its moves are legal straight steps (the walker's
    line of sight to the cells around it, :func:`move_sight_offsets`: one bit per move, through a
    learned linear map into the ``Y`` token's embedding). It is an observation, not a constraint:
    nothing forbids the model a blocked move; it learns from the training routes what to make of it.

    ``move_features``: each move is also scored from what lies along and at its end
    (:meth:`move_scores`): wherever the model is about to choose a move (after a waypoint's ``DY``,
    or its ``R``), a term is added to every move's logit, the product of a vector read from the
    hidden state and the move's view: the observation of the cell the move leads to, whether the
    move is a legal straight step, the mean cost of the cells it crosses, and how it relates to the
    goal (progress, angle, length, arrival, distance left). The same features on every twin, so the
    policy "take the legal, bright step towards the goal" transfers; still observations, not a
    constraint or a search: nothing is looked up beyond the move's own cells.

    ``previous`` (with ``move_features``): a move's view also says whether it leads back to the
    previous waypoint (within half the longest move of it): the walker remembers where it came
    from. The move into a waypoint is read from the sequence when it is there (``M X Y ..``);
    where a row starts at its waypoint (training under Markov attention, the decoders' context
    ``step``) it is the ``came_from`` argument of :meth:`forward` (the move token into each row's
    waypoint, -1 for none).

    ``visited`` (with ``move_features``, for a model trained with Markov attention): a move's view also
    says whether it ends within half the longest move of any waypoint of the route before the current
    one: the walker remembers the whole way it came, so it can learn not to walk in circles. Each row's
    earlier waypoints are the ``visited`` argument of :meth:`forward` (``[rows, K, 2]``: their ``X`` and
    ``Y`` tokens, -1 padding), written by the packer in training and by the decoders' reader.

    ``trail`` (likewise): a move's view also says whether its cells cross the route so far and whether
    it ends on it, read from the ``trail`` argument of :meth:`forward` (``[rows, 2 reach + 1, 2 reach + 1]``
    bool patches of :mod:`ctmap.routelm.trail`; none given: an empty trail).
    """

    def __init__(self, lm, tok, agnostic: bool = False, sight: bool = False, move_features: bool = False,
                 previous: bool = False, visited: bool = False, trail: bool = False):
        super().__init__()
        self.lm = lm
        self.x0, self.y0, self.r0 = int(tok.x0), int(tok.y0), int(tok.r0)
        self.dx0, self.dy0, self.m0 = int(tok.dx0), int(tok.dy0), int(tok.m0)
        self.span = (int(tok.ny), int(tok.nx))
        self.agnostic = bool(agnostic)
        n = lm.config.n_embd
        self.proj = torch.nn.Linear(N_FEATURES, n, bias=False)
        torch.nn.init.normal_(self.proj.weight, std=0.02)
        if self.agnostic:
            self.place = torch.nn.Parameter(torch.randn(2, n) * 0.02)  # the X and the Y token
            self.off_x = torch.nn.Linear(N_OFFSET, n)
            self.off_y = torch.nn.Linear(N_OFFSET, n)
            for lin in (self.off_x, self.off_y):
                torch.nn.init.normal_(lin.weight, std=0.02)
                torch.nn.init.zeros_(lin.bias)
            self.register_buffer("off_dx", torch.from_numpy(offset_features(np.arange(1 - tok.nx, tok.nx))),
                                 persistent=False)
            self.register_buffer("off_dy", torch.from_numpy(offset_features(np.arange(1 - tok.ny, tok.ny))),
                                 persistent=False)
        self.sight = bool(sight)
        self.reach = int(tok.max_step)
        if self.sight:
            self.sight_proj = torch.nn.Linear(len(tok.moves), n, bias=False)
            torch.nn.init.normal_(self.sight_proj.weight, std=0.02)
        self.move_features = bool(move_features)
        self.previous = bool(previous) and self.move_features
        self.visited = bool(visited) and self.move_features
        self.trail = bool(trail) and self.move_features
        if self.sight or self.move_features:
            off = move_sight_offsets(tok.moves)
            self.register_buffer("sight_off", torch.from_numpy(off), persistent=False)
        self.register_buffer("cost_pad", None, persistent=False)
        if self.move_features:
            self.n_moves = len(tok.moves)
            self.register_buffer("move_xy", torch.from_numpy(np.asarray(tok.moves, np.int64)), persistent=False)
            crossed = ~(off == 0).all(axis=2)  # the move's cells but the waypoint (and the padding)
            self.register_buffer("line_w", torch.from_numpy((crossed / np.maximum(1, crossed.sum(1, keepdims=True)))
                                                            .astype(np.float32)), persistent=False)
            self.move_obs = torch.nn.Linear(N_FEATURES, MOVE_WIDTH)
            self.move_geo = torch.nn.Linear(N_MOVE_SCALARS + self.previous + self.visited + 2 * self.trail,
                                             MOVE_WIDTH, bias=False)
            self.move_query = torch.nn.Linear(n, MOVE_WIDTH)
            for lin in (self.move_obs, self.move_geo, self.move_query):
                torch.nn.init.normal_(lin.weight, std=0.02)
            torch.nn.init.zeros_(self.move_query.weight)  # starts as the model without it
            torch.nn.init.normal_(self.move_query.bias, std=0.1)
        if self.trail:  # each move's own cells after the waypoint (its Bresenham line), padded and masked
            from ..routing.geometry import bresenham

            lines = [bresenham(0, 0, int(dx), int(dy))[1:] for dx, dy in tok.moves]
            line_off = np.zeros((len(lines), max(1, *map(len, lines)), 2), np.int64)
            line_on = np.zeros(line_off.shape[:2], bool)
            for k, cells in enumerate(lines):
                line_off[k, :len(cells)], line_on[k, :len(cells)] = cells, True
            self.register_buffer("line_off", torch.from_numpy(line_off), persistent=False)
            self.register_buffer("line_on", torch.from_numpy(line_on), persistent=False)
        self.register_buffer("walk_pad", None, persistent=False)
        self.register_buffer("feats", None, persistent=False)

    @property
    def config(self):
        return self.lm.config

    def set_features(self, feats: np.ndarray, walkable: np.ndarray | None = None) -> None:
        """Use ``feats`` (``ny x nx x N_FEATURES``, :func:`cell_features`) and, for a model with
        ``sight``, the twin's ``walkable`` mask (``ny x nx``) from now on."""
        ok = feats.ndim == 3 and feats.shape[2] == N_FEATURES
        if self.agnostic:
            ok = ok and feats.shape[0] <= self.span[0] and feats.shape[1] <= self.span[1]
        else:
            ok = ok and tuple(feats.shape[:2]) == self.span
        if not ok:
            want = (f"at most {self.span[0]} x {self.span[1]} cells" if self.agnostic
                    else f"{self.span[0]} x {self.span[1]} cells, the size of the twin it was trained on")
            raise InvalidInput(f"features of shape {tuple(feats.shape)}: the model reads twins of {want} "
                               f"with {N_FEATURES} features per cell" + ("" if self.agnostic else
                               "; a map-agnostic model (a preset with agnostic=True) reads any twin"))
        if self.sight or self.move_features:
            if walkable is None or tuple(np.shape(walkable)) != tuple(feats.shape[:2]):
                raise InvalidInput("this model sees which moves are legal: give the twin's walkable mask "
                                   "(the shape of the features) with the features")
            r = self.reach
            pad = np.zeros((feats.shape[0] + 2 * r, feats.shape[1] + 2 * r), np.float32)
            pad[r:r + feats.shape[0], r:r + feats.shape[1]] = np.asarray(walkable, bool)
            self.walk_pad = torch.from_numpy(pad)
            # the cells' own cost (the last feature, standardised); off the map as a dead cell (the highest)
            cost = np.full(pad.shape, float(feats[..., -1].max()), np.float32)
            cost[r:r + feats.shape[0], r:r + feats.shape[1]] = feats[..., -1]
            self.cost_pad = torch.from_numpy(cost)
        self.feats = torch.from_numpy(np.ascontiguousarray(feats, np.float32))

    def in_sight(self, ix, iy):
        """``[n, n_moves]`` (1.0 / 0.0): which moves from the cells ``(ix, iy)`` (integer tensors) are legal steps."""
        off, r = self.sight_off, self.reach
        cells = self.walk_pad[iy[:, None, None] + r + off[None, :, :, 1], ix[:, None, None] + r + off[None, :, :, 0]]
        return cells.amin(dim=2)

    def forward(self, input_ids, came_from=None, visited=None, trail=None, **kwargs):
        if self.feats is None:
            raise RuntimeError("the observing model has no features yet: set_features(cell_features(twin))")
        emb = self.lm.transformer.wte(input_ids)
        prev = torch.nn.functional.pad(input_ids[:, :-1], (1, 0), value=-1)
        is_y = (input_ids >= self.y0) & (input_ids < self.r0) & (prev >= self.x0) & (prev < self.y0)
        if self.agnostic:
            emb = self._relative(input_ids, emb)
        if bool(is_y.any()):
            iy, ix = input_ids[is_y] - self.y0, prev[is_y] - self.x0
            seen = self.proj(self.feats[iy, ix])
            if self.sight:
                seen = seen + self.sight_proj(self.in_sight(ix, iy))
            add = torch.zeros_like(emb)
            add[is_y] = seen.to(emb.dtype)
            emb = emb + add
        if not self.move_features:
            return self.lm(inputs_embeds=emb, **kwargs)
        labels = kwargs.pop("labels", None)  # the loss is taken after the move scores are added
        out = self._add_move_scores(input_ids, self.lm(inputs_embeds=emb, output_hidden_states=True, **kwargs),
                                    kwargs.get("logits_to_keep", 0), came_from, visited, trail)
        if labels is not None:  # the wrapped model's loss: the next token's cross-entropy, -100 ignored
            out.loss = torch.nn.functional.cross_entropy(out.logits[:, :-1].flatten(0, 1).float(),
                                                         labels[:, 1:].flatten(), ignore_index=-100)
        return out

    def _add_move_scores(self, ids, out, keep, came_from=None, visited=None, trail=None):
        """Add :meth:`move_scores` to the move logits of ``out`` wherever a move is chosen next:
        at a waypoint's ``R`` (read after its ``X Y DX DY``), or at its ``DY`` (after ``X Y DX``)
        unless an ``R`` follows it (the waypoint's signal, which the decoders write themselves)."""
        n_tok = ids.shape[1]
        cols = torch.arange(n_tok - keep if keep else 0, n_tok) if isinstance(keep, int) else keep.flatten()
        pad = torch.nn.functional.pad(ids, (6, 1), value=-1)
        back = [pad[:, cols + 6 - s] for s in range(7)]  # the token at each column, 1 .. 6 before it
        then = pad[:, cols + 7]  # the token after it (-1: none given)

        def kind(t, lo, hi):
            return (t >= lo) & (t < hi)

        x, y, dx, dy, r = (self.x0, self.y0), (self.y0, self.r0), (self.dx0, self.dy0), (self.dy0, self.m0), \
            (self.r0, self.dx0)
        at_dy = kind(back[0], *dy) & kind(back[1], *dx) & kind(back[2], *y) & kind(back[3], *x) & ~kind(then, *r)
        at_r = kind(back[0], *r) & kind(back[1], *dy) & kind(back[2], *dx) & kind(back[3], *y) & kind(back[4], *x)
        hidden = out.hidden_states[-1]
        out.hidden_states = None
        b, c = torch.nonzero(at_dy | at_r, as_tuple=True)
        if len(b) == 0:
            return out
        k = at_r[b, c].long()  # the waypoint's tokens sit one further back after an R
        pick = torch.stack(back)[:, b, c]  # [7, n]
        n_sel = torch.arange(len(b))
        ix = pick[3 + k, n_sel] - self.x0
        iy = pick[2 + k, n_sel] - self.y0
        gx = pick[1 + k, n_sel] - self.dx0 - (self.span[1] - 1)
        gy = pick[k, n_sel] - self.dy0 - (self.span[0] - 1)
        into = None
        if self.previous:  # the move into the waypoint: in the sequence, else the row's came_from
            into = pick[4 + k, n_sel]
            if came_from is not None:
                row = torch.as_tensor(came_from, dtype=torch.long).flatten()[b]
                into = torch.where(kind(into, self.m0, self.m0 + self.n_moves), into, row)
        seen = None  # the row's earlier waypoints as cells ([n, K, 2]; -1: none); none given: move_scalars' empty memory
        if self.visited and visited is not None:
            v = torch.as_tensor(visited, dtype=torch.long)[b]
            seen = torch.where(v[..., :1] >= 0, torch.stack([v[..., 0] - self.x0, v[..., 1] - self.y0], dim=2), -1)
        patch = torch.as_tensor(trail, dtype=torch.bool)[b] if self.trail and trail is not None else None
        scores = self.move_scores(ix, iy, gx, gy, hidden[b, cols[c]], into, seen, patch)
        add = torch.zeros_like(out.logits)
        add[b, c, self.m0:self.m0 + self.n_moves] = scores.to(add.dtype)
        out.logits = out.logits + add
        return out

    def move_scalars(self, ix, iy, gx, gy, into=None, seen=None, trail=None):
        """``[n, n_moves, N_MOVE_SCALARS]``: the scalars of each move from the waypoints ``(ix, iy)``
        with the goal at offset ``(gx, gy)`` cells: in sight (1/0, :meth:`in_sight`), the mean cost
        of the cells it crosses (their own standardised cost, the last feature of
        :func:`cell_features`; off the map as a dead cell), progress towards the goal over the
        longest move, the cosine of its angle to the goal, its length over the longest move,
        arrival at the goal (1/0) and ``log(1 + distance left)`` over ``log(1025)``; with
        ``previous``, last, whether it ends within half the longest move of the previous waypoint
        (``into``: the move token that led to each waypoint; anything else, e.g. -1, for none); with
        ``visited``, last, whether it ends within half the longest move of any earlier waypoint (``seen``:
        ``[n, K, 2]`` cells ``(ix, iy)``, -1 for none); with ``trail``, last, whether the move's cells
        cross the trail and whether it ends on it (``trail``: ``[n, 2 reach + 1, 2 reach + 1]`` bool
        patches, :mod:`ctmap.routelm.trail`; None: empty)."""
        mv = self.move_xy.float()
        off, r = self.sight_off, self.reach
        crossed = self.cost_pad[iy[:, None, None] + r + off[None, :, :, 1], ix[:, None, None] + r + off[None, :, :, 0]]
        goal = torch.stack([gx, gy], dim=1).float()
        d0 = goal.norm(dim=1, keepdim=True)
        left = (goal[:, None, :] - mv[None]).norm(dim=2)
        length = mv.norm(dim=1)[None, :].expand_as(left)
        cosine = (goal @ mv.T) / (d0 * length).clamp(min=1e-6)
        cols = [self.in_sight(ix, iy), (crossed * self.line_w[None]).sum(2), (d0 - left) / r, cosine,
                length / r, (left < 0.5).float(), torch.log1p(left) / float(np.log(1025.0))]
        if self.previous:
            into = torch.full_like(ix, -1) if into is None else into
            known = (into >= self.m0) & (into < self.m0 + self.n_moves)
            came = self.move_xy[(into - self.m0).clamp(0, self.n_moves - 1)].float()  # [n, 2]
            gap = (mv[None] + came[:, None, :]).norm(dim=2)  # from the move's end to the previous waypoint
            cols.append(((gap <= r / 2) & known[:, None]).float())
        if self.visited:
            seen = torch.full((len(ix), 1, 2), -1, dtype=torch.long) if seen is None else seen
            rel = (seen - torch.stack([ix, iy], dim=1)[:, None, :]).float()  # [n, K, 2]: from the waypoint
            gap = (mv[None, :, None, :] - rel[:, None, :, :]).norm(dim=3)  # [n, moves, K]
            near = (gap <= r / 2) & (seen[:, None, :, 0] >= 0)
            cols.append(near.any(dim=2).float())
        if self.trail:
            side = 2 * r + 1
            patch = torch.zeros((len(ix), side, side), dtype=torch.bool) if trail is None else trail
            rows = torch.arange(len(ix))[:, None, None]
            lo = self.line_off
            on = patch[rows, r + lo[None, :, :, 1], r + lo[None, :, :, 0]] & self.line_on[None]  # [n, moves, L]
            cols += [on.any(dim=2).float(), patch[rows[:, :, 0], r + self.move_xy[None, :, 1], r + self.move_xy[None, :, 0]].float()]
        return torch.stack(cols, dim=2)

    def move_scores(self, ix, iy, gx, gy, hidden, into=None, seen=None, trail=None):
        """``[n, n_moves]``: the term each move's logit gets at the waypoints ``(ix, iy)`` with the
        goal at offset ``(gx, gy)`` cells, read with the hidden states ``hidden`` (``[n, n_embd]``).

        A move's view (``MOVE_WIDTH`` wide, ReLU) is a learned linear map of the observation of the
        cell it leads to (:func:`cell_features`, clamped to the map: a move off it is out of sight)
        plus one of its :meth:`move_scalars`; the score is the view's dot product with a learned
        linear map of the hidden state."""
        mv = self.move_xy
        ny, nx = self.feats.shape[:2]
        tx = (ix[:, None] + mv[None, :, 0]).clamp(0, nx - 1)
        ty = (iy[:, None] + mv[None, :, 1]).clamp(0, ny - 1)
        if len(ix) * self.n_moves > ny * nx:  # many waypoints (training): map every cell once, then gather
            view = self.move_obs(self.feats)[ty, tx]
        else:
            view = self.move_obs(self.feats[ty, tx])
        view = torch.relu(view + self.move_geo(self.move_scalars(ix, iy, gx, gy, into, seen, trail)))
        return (view * self.move_query(hidden)[:, None, :]).sum(2)

    def _relative(self, ids, emb):
        """The map-agnostic embeddings: one vector per coordinate kind, offsets through their features."""
        is_x = (ids >= self.x0) & (ids < self.y0)
        is_y = (ids >= self.y0) & (ids < self.r0)
        emb = torch.where(is_x[..., None], self.place[0].to(emb.dtype), emb)
        emb = torch.where(is_y[..., None], self.place[1].to(emb.dtype), emb)
        is_dx = (ids >= self.dx0) & (ids < self.dy0)
        is_dy = (ids >= self.dy0) & (ids < self.m0)
        if bool(is_dx.any()) or bool(is_dy.any()):
            emb = emb.clone()
            emb[is_dx] = self.off_x(self.off_dx[ids[is_dx] - self.dx0]).to(emb.dtype)
            emb[is_dy] = self.off_y(self.off_dy[ids[is_dy] - self.dy0]).to(emb.dtype)
        return emb

    def save_pretrained(self, path) -> None:
        """The wrapped model's files plus ``observe.pt`` (the projection, and the map-agnostic
        embeddings of an agnostic model) in ``path``."""
        self.lm.save_pretrained(path)
        torch.save({k: v for k, v in self.state_dict().items() if not k.startswith("lm.")}, Path(path) / "observe.pt")

    def load_projection(self, path) -> None:
        sd = torch.load(Path(path) / "observe.pt", weights_only=True)
        if set(sd) == {"weight"}:  # written before the map-agnostic inputs: the projection alone
            sd = {"proj.weight": sd["weight"]}
        own = {k for k in self.state_dict() if not k.startswith("lm.")}
        if set(sd) != own:
            raise InvalidInput(f"{path}/observe.pt holds {sorted(sd)}, the model needs {sorted(own)}")
        self.load_state_dict(sd, strict=False)
