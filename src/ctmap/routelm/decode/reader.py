"""Reading the model: incremental forward passes (:class:`_Stepper`) and the decoding context (:class:`_Reader`).

The reader owns what the model reads before each move: in context ``route`` the query and the route
so far (one growing key/value cache), in context ``step`` the query from the current waypoint and
that waypoint only, and for a model trained with Markov attention the query's cache kept once and
each waypoint read alone after it, several in one batched call (:meth:`_Reader.after_many`).
PyTorch and transformers are imported lazily (only a decode needs them).
"""

from __future__ import annotations

import numpy as np

from ..batches import _padded_cells
from ..trail import trail_patch
from .loading import RouteModel


class _Stepper:
    """Incremental forward passes with a key/value cache; log-probabilities as numpy arrays."""

    def __init__(self, model):
        self.model = model

    def start(self, ids: list[int], came_from: int | None = None, path=None, here=None):
        """Run the prompt; returns ``(cache, logprobs of the next token)``. ``came_from``, ``path`` and
        ``here``: :meth:`into`."""
        import torch  # lazy: torch and transformers only when decoding
        from transformers import DynamicCache

        cache = DynamicCache()
        with torch.no_grad():
            out = self.model(input_ids=torch.tensor([ids]), cache=cache, use_cache=True, logits_to_keep=1,
                             **self.into([came_from], [path], [here]))
        return cache, _logsoftmax(out.logits[0, -1])

    def feed(self, cache, ids: list[int], came_from: int | None = None, path=None, here=None):
        """Append ``ids`` to ``cache`` (in place); returns the log-probabilities after the last one."""
        import torch  # lazy: pulls torch

        with torch.no_grad():
            out = self.model(input_ids=torch.tensor([ids]), cache=cache, use_cache=True, logits_to_keep=1,
                             **self.into([came_from], [path], [here]))
        return _logsoftmax(out.logits[0, -1])

    def into(self, moves: list, paths: list | None = None, heres: list | None = None) -> dict:
        """The ``came_from`` argument (the move token into each row's waypoint) for a model that
        remembers its previous waypoint (``Preset.previous``), and the ``visited`` argument (each row's
        earlier waypoints, ``paths``: lists of cells ``(x, y)``, None or empty for none, as ``X``/``Y``
        tokens) for one that remembers the whole way (``Preset.visited``), and the ``trail`` argument (the
        patch of :func:`ctmap.routelm.trail.trail_patch` at each row's waypoint ``heres`` after its
        ``paths``) for one that reads the route's cells (``Preset.trail``); nothing for any other model."""
        import torch  # lazy: pulls torch

        m = self.model
        extra = {}
        if getattr(m, "previous", False) and not all(c is None for c in moves):
            extra["came_from"] = torch.tensor([-1 if c is None else int(c) for c in moves])
        if getattr(m, "visited", False):  # as the packer writes them in training: X, Y tokens, -1 padding
            extra["visited"] = _padded_cells([[(m.x0 + int(x), m.y0 + int(y)) for x, y in p or []]
                                              for p in (paths or [None] * len(moves))])
        if getattr(m, "trail", False):
            side = 2 * m.reach + 1
            extra["trail"] = torch.from_numpy(np.stack([
                trail_patch(p, h, m.reach) if p and h is not None else np.zeros((side, side), bool)
                for p, h in zip(paths or [None] * len(moves), heres or [None] * len(moves))]))
        return extra


def _logsoftmax(logits) -> np.ndarray:
    import torch  # lazy: pulls torch

    return torch.log_softmax(logits.float(), dim=-1).numpy()


class _Reader:
    """What the model reads before each move (the decoding context).

    Without ``prompt_at`` (context ``route``): the query and the route so far, one growing
    key/value cache. With it (context ``step``): before each move, the query *from the current
    waypoint* (``prompt_at(pos)``: the record's messages with that start) and that waypoint's tokens
    only, the start of a training answer; the route so far is not in the context (the cache is None).
    """

    def __init__(self, rm: "RouteModel", prompt: list[int], prompt_at=None):
        self.st = _Stepper(rm.model)
        self.prompt = prompt
        self.prompt_at = prompt_at
        self.stepwise = prompt_at is not None
        # a model trained with Markov attention reads, in context step, the query and the waypoint
        # alone, the waypoint at the positions after the query (as in its training)
        self.markov = self.stepwise and rm.markov
        self.base = None

    def begin(self, head: list[int]):
        """``(cache, logprobs)`` at the start; ``head`` is ``[HDR] X Y DX DY (R)`` of the start (no way before it)."""
        if self.markov:  # the query and the header are read once; a waypoint is X Y DX DY (R)
            if self.base is None or self.hdr != head[0]:
                self.base = self.st.start(self.prompt + [head[0]])[0]
            self.hdr = head[0]
            return None, self.after(None, head, None)
        self.hdr = head[0]
        cache, lp = self.st.start(self.prompt + head)
        return (None if self.stepwise else cache), lp

    def after(self, cache, ids: list[int], pos, path=None):
        """Log-probabilities of the next token after writing ``ids`` (``M X Y DX DY (R)``) to ``pos``;
        ``path``: the route's waypoints before ``pos`` (from the start; read by a ``visited`` model)."""
        if self.markov:  # the waypoint alone: without the move into it (or the header)
            lp = self.st.feed(self.base, ids[1:], came_from=ids[0], path=path, here=pos)
            self.base.crop(-(len(ids) - 1))  # back to the query and the header
            return lp
        if not self.stepwise:
            return self.st.feed(cache, ids)
        return self.st.start(self.prompt_at(pos) + [self.hdr] + ids[1:], came_from=ids[0], path=path, here=pos)[1]

    def after_many(self, items: list[tuple]) -> list[np.ndarray]:
        """:meth:`after` for several ``(cache, ids, pos[, path])`` (a beam's new waypoints). A Markov reader
        reads them in one batched call: every waypoint reads the same query cache."""
        items = [tuple(it) + (None,) * (4 - len(it)) for it in items]
        if not self.markov or len(items) < 2 or len({len(it[1]) for it in items}) > 1:
            return [self.after(cache, ids, pos, path) for cache, ids, pos, path in items]
        import torch  # lazy: torch and transformers only when decoding
        from transformers import DynamicCache

        b = len(items)
        cache = DynamicCache(ddp_cache_data=[(la.keys.expand(b, -1, -1, -1), la.values.expand(b, -1, -1, -1))
                                             for la in self.base.layers])
        with torch.no_grad():
            out = self.st.model(input_ids=torch.tensor([it[1][1:] for it in items]), cache=cache, use_cache=True,
                                logits_to_keep=1, **self.st.into([it[1][0] for it in items], [it[3] for it in items],
                                                                 [it[2] for it in items]))
        return [_logsoftmax(out.logits[i, -1]) for i in range(b)]
