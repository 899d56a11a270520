"""The route language model: a small GPT-2 style causal transformer built from a config.

No weights are downloaded: :func:`build_model` creates a ``transformers.GPT2LMHeadModel`` from a
``GPT2Config`` sized by a preset, with the vocabulary of the task tokenizer
(:mod:`ctmap.routelm.tokenizer`). Coordinate tokens start from a *Fourier embedding* of their value
(sines and cosines of ``ix`` over periods from 4 cells to twice the grid width, columns in one half
of the embedding, rows in the other; RSS tokens over the dBm range), plus small noise. The input and
output embeddings are tied, so the output layer scores neighbouring columns and rows alike from the
first step. With the preset's ``observe`` (the default), each waypoint also carries what can be seen
of the twin from it, the signal cost down the eight directions and how far each is free
(:mod:`ctmap.routelm.observe`); what to make of it, and everything beyond those straight lines,
the model learns from the training routes.

Presets (``PRESETS``) fix the architecture and the training schedule. ``tiny`` is for tests (about
half a minute on two cores); ``default`` is the model of the benchmark (see ``benchmarks/routelm.py``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InvalidQuery
from .tokenizer import RouteTokenizer


#: the preset fields that change what an observing model reads (:class:`ctmap.routelm.observe.ObservingLM`);
#: each is left out of :meth:`Preset.to_dict` when off, so a preset without them hashes as before they existed
FLAGS = ("agnostic", "sight", "move_features", "previous", "visited", "trail")


@dataclass(frozen=True)
class Preset:
    """Architecture and training schedule of a route model.

    n_layer, n_head, n_embd : transformer depth, heads and width.
    epochs : passes over the training records; batch_size : records per step; lr : peak AdamW
    learning rate (linear warm-up over ``warmup`` of the steps, cosine decay to 10%).
    max_minutes : the preset's time budget on this project's 2-core machine, minutes. Training is
        defined by its steps and does not stop on it: the wall-clock safety net is
        :data:`ctmap.routelm.train.CAP_FACTOR` times it (``train(cap_minutes=)`` overrides; a run
        stopped by it is recorded as ``capped``). Kept in :meth:`to_dict` as before, so the
        configuration hash of a preset is what it was (its steps are the same).
    augment : sub-routes added per training route (with its reversal; :mod:`ctmap.routelm.targets`),
        0 for none; recover : expert routes from cells off each training route (recovery examples,
        :func:`ctmap.routelm.targets.recovery_routes`), 0 for none; compact_tol : allowed relative
        cost increase of the compact targets.
    observe : add the observation of the twin around each waypoint to its ``Y`` token's embedding
        (:mod:`ctmap.routelm.observe`); the model then needs the twin to run.
    markov : train each waypoint to read only the query and itself (:func:`markov_attention`): the
        model learns the policy "from this waypoint, this move" that decoding in context ``step``
        asks for, and cannot lean on the moves before it (not even the one that led there).
    agnostic : the model's inputs say nothing of absolute position (one embedding for every ``X``
        token, one for every ``Y``, offsets to the goal through smooth features; the tokenizer spans
        :data:`ctmap.routelm.tokenizer.AGNOSTIC_SPAN` cells): it reads any twin up to that size,
        not only the one it was trained on (:class:`ctmap.routelm.observe.ObservingLM`). Needs ``observe``.
    sight : each waypoint also sees which of its moves are legal straight steps (one bit per move,
        :func:`ctmap.routelm.observe.move_sight_offsets`); an observation, not a constraint. Needs ``observe``.
    move_features : each move's logit also gets a term read from the move's own view (the cell it
        leads to, whether it is a legal step, the cost it crosses, how it relates to the goal;
        :meth:`ctmap.routelm.observe.ObservingLM.move_scores`). Needs ``observe``.
    previous : with ``move_features``, each move also sees whether it leads back to the previous
        waypoint (the walker remembers where it came from; a Markov policy otherwise cannot).
    visited : with ``move_features`` and ``markov``, each move also sees whether it leads back near any waypoint
        of the route so far (the walker remembers the whole way it came, not only the last step: a Markov
        policy otherwise walks in loops when free); an observation, not a constraint.
    trail : with ``move_features`` and ``markov``, each move also sees whether its cells cross the
        route so far (the rasterised polyline of the waypoints before it) and whether it ends on it
        (:mod:`ctmap.routelm.trail`): the exact memory of the way, where ``visited`` is a coarse one.
    threads : PyTorch CPU threads of its training (an execution setting: left out of
        :meth:`to_dict`, so of the run's configuration hash). ``default`` trains with 2: alone on
        this 2-core machine all 3 epochs (5,700 steps) took 620 s, against 3,792 steps in the 720 s
        cap with 1; ``tiny`` with 1, since 2 made its small steps 10x slower (threads waiting).
    """

    n_layer: int
    n_head: int
    n_embd: int
    epochs: int
    batch_size: int
    lr: float
    warmup: float = 0.05
    weight_decay: float = 0.01
    dropout: float = 0.0
    max_minutes: float = 15.0
    augment: int = 0
    recover: int = 0
    compact_tol: float = 0.005
    observe: bool = True
    markov: bool = False
    agnostic: bool = False
    sight: bool = False
    move_features: bool = False
    previous: bool = False
    visited: bool = False
    trail: bool = False
    threads: int = 1

    def to_dict(self) -> dict:
        d = asdict(self)
        del d["threads"]
        for k in FLAGS:
            if not d[k]:
                del d[k]
        return d


PRESETS: dict[str, Preset] = {
    # tiny trains in under half a minute on the tests' small twin, default in about 10 minutes; the
    # safety net is CAP_FACTOR x max_minutes (12 and 48 minutes) and the schedule follows the steps alone
    "tiny": Preset(n_layer=2, n_head=2, n_embd=64, epochs=8, batch_size=16, lr=3e-3, max_minutes=3.0, markov=True),
    "default": Preset(n_layer=3, n_head=4, n_embd=96, epochs=3, batch_size=8, lr=3e-3, dropout=0.0,
                      max_minutes=12.0, augment=2, recover=16, markov=True, threads=2),
    # the default model, map-agnostic, with sight and move features: it reads any twin up to 1024 x 1024
    # cells, so it can be trained on several areas (train(also=)) and adapted to a new one (preset
    # adapt); the move features make a step about 2.6x the default's (all 4,989 steps on the default
    # twin's 1,000 pairs: about 40 minutes alone on this 2-core machine)
    "agnostic": Preset(n_layer=3, n_head=4, n_embd=96, epochs=3, batch_size=8, lr=3e-3, dropout=0.0,
                       max_minutes=40.0, augment=2, recover=16, markov=True, agnostic=True, sight=True,
                       move_features=True, previous=True, threads=2),
    # the same with the trail (the exact memory of the route so far, ctmap.routelm.trail): free decoding
    # 64 % success (54-73) on the default twin's 100 validation queries after its three epochs (3,696 s on
    # two threads), against 23 % for one epoch without it; its constrained A* (which reads every cell with
    # an empty trail) 67.4 % [54.2, 80.5] with 2 of 20 queries unfinished at the 20 s cap, not yet compared
    # with the agnostic preset's three epochs on the same queries, so ctmap reproduce keeps that one
    "agnostic-trail": Preset(n_layer=3, n_head=4, n_embd=96, epochs=3, batch_size=8, lr=3e-3, dropout=0.0,
                             max_minutes=40.0, augment=2, recover=16, markov=True, agnostic=True, sight=True,
                             move_features=True, previous=True, trail=True, threads=2),
    # the schedule of adapting a trained map-agnostic model to a new area (train(init_model=M)): the
    # architecture is the model's; one epoch over at most 200 pairs, 214-356 s of training with the
    # agnostic preset's model on this machine (one thread, a second job beside it)
    "adapt": Preset(n_layer=3, n_head=4, n_embd=96, epochs=1, batch_size=8, lr=1e-3, max_minutes=5.0, augment=2,
                    recover=16, markov=True, agnostic=True, threads=2),
}


def get_preset(name: str | Preset) -> Preset:
    """Look a preset up by name (``tiny``, ``default``, ``agnostic``, ``agnostic-trail`` or ``adapt``), or pass a
    :class:`Preset` through."""
    if isinstance(name, Preset):
        return name
    if name not in PRESETS:
        raise InvalidQuery(f"unknown preset '{name}'; choose one of {', '.join(PRESETS)}")
    return PRESETS[name]


def fourier_features(values: np.ndarray, n_features: int, span: float) -> np.ndarray:
    """Sine/cosine features of ``values`` (``len(values) x n_features``), periods 4 .. 2*span."""
    n_freq = max(1, n_features // 2)
    periods = np.geomspace(4.0, max(8.0, 2.0 * span), n_freq)
    ang = 2 * np.pi * np.asarray(values, float)[:, None] / periods[None, :]
    feats = np.concatenate([np.sin(ang), np.cos(ang)], axis=1)
    out = np.zeros((len(values), n_features))
    out[:, :feats.shape[1]] = feats[:, :n_features]
    return out


def coordinate_embedding_init(tok: RouteTokenizer, n_embd: int, scale: float = 0.05, seed: int = 0) -> np.ndarray:
    """Initial embedding matrix (``vocab x n_embd``): Fourier rows for coordinate/RSS tokens, noise elsewhere."""
    rng = np.random.default_rng(seed)
    emb = rng.normal(0.0, 0.02, (tok.vocab_size, n_embd))
    half = n_embd // 2
    xs = fourier_features(np.arange(tok.nx), half, tok.nx)
    ys = fourier_features(np.arange(tok.ny), n_embd - half, tok.ny)
    rs = fourier_features(np.arange(tok.rss_min, tok.rss_max + 1), n_embd, tok.rss_max - tok.rss_min)
    emb[tok.x0:tok.y0, :half] += scale * xs
    emb[tok.y0:tok.r0, half:] += scale * ys
    emb[tok.r0:tok.dx0] += scale * rs
    emb[tok.dx0:tok.dy0, :half] += scale * fourier_features(np.arange(-tok.nx + 1, tok.nx), half, tok.nx)
    emb[tok.dy0:tok.m0, half:] += scale * fourier_features(np.arange(-tok.ny + 1, tok.ny), n_embd - half, tok.ny)
    span = 2 * tok.max_step
    emb[tok.m0:tok.w0, :half] += scale * fourier_features(tok.moves[:, 0], half, span)
    emb[tok.m0:tok.w0, half:] += scale * fourier_features(tok.moves[:, 1], n_embd - half, span)
    return emb.astype(np.float32)


def build_model(tok: RouteTokenizer, preset: str | Preset, n_positions: int, seed: int = 0,
                features: np.ndarray | None = None):
    """A fresh (untrained) ``GPT2LMHeadModel`` for the tokenizer, sized by ``preset``.

    ``n_positions`` is the longest sequence the model can read (tokens). The same call with the same
    seed gives the same weights: it is also the "untuned model" of the evaluation. With the preset's
    ``observe``, the model is wrapped in :class:`ctmap.routelm.observe.ObservingLM` reading
    ``features`` (:func:`ctmap.routelm.observe.cell_features` of the twin; or set later).
    """
    import torch
    from transformers import GPT2Config, GPT2LMHeadModel

    p = get_preset(preset)
    if p.n_embd % p.n_head:
        raise InvalidQuery(f"n_embd {p.n_embd} is not a multiple of n_head {p.n_head}")
    for flag in ("visited", "trail"):
        if getattr(p, flag) and not (p.observe and p.move_features and p.markov):
            raise InvalidQuery(f"a preset with {flag}=True needs observe, move_features and markov (the memory is a "
                               "move feature, written per waypoint row under Markov attention)")
    cfg = GPT2Config(vocab_size=tok.vocab_size, n_positions=int(n_positions), n_embd=p.n_embd,
                     n_layer=p.n_layer, n_head=p.n_head, resid_pdrop=p.dropout, embd_pdrop=p.dropout,
                     attn_pdrop=p.dropout, bos_token_id=tok.bos_id, eos_token_id=tok.eos_id,
                     pad_token_id=tok.pad_id, tie_word_embeddings=True)
    torch.manual_seed(seed)
    model = GPT2LMHeadModel(cfg)
    with torch.no_grad():
        model.transformer.wte.weight.copy_(torch.from_numpy(coordinate_embedding_init(tok, p.n_embd, seed=seed)))
    model.tie_weights()
    if not p.observe:
        return model
    from .observe import ObservingLM  # lazy: pulls torch

    wrapped = ObservingLM(model, tok, **{k: getattr(p, k) for k in FLAGS})
    if features is not None:  # the cell features, or (cell features, walkable mask)
        wrapped.set_features(*(features if isinstance(features, tuple) else (features,)))
    return wrapped


def n_parameters(model) -> int:
    """Number of distinct trainable parameters (tied embeddings counted once)."""
    seen, total = set(), 0
    for prm in model.parameters():
        if id(prm) not in seen and prm.requires_grad:
            seen.add(id(prm))
            total += prm.numel()
    return total


def set_threads(n: int = 2) -> None:
    """Limit PyTorch to ``n`` CPU threads (the machine is shared; never more than 2)."""
    import torch

    torch.set_num_threads(max(1, min(2, int(n))))


def cosine_lr(step: int, total: int, warmup: float) -> float:
    """Learning-rate multiplier: linear warm-up over ``warmup`` of the steps, cosine to 0.1; by the
    step count alone, so the schedule (and the model) does not depend on the machine's speed."""
    w = max(1, int(warmup * total))
    if step < w:
        return (step + 1) / w
    t = (step - w) / max(1, total - w)
    return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, t)))


def markov_attention(starts, n_prompt: list[int], lengths: list[int]):
    """``(attention mask, position ids)`` under which every waypoint reads the query and itself only.

    ``starts`` : bool ``[B, T]``, True at the first token of each waypoint of the answers (after
    the shared part). The shared part (the first ``n_prompt[b]`` tokens: the query and the route
    header) reads itself causally; the tokens of a waypoint (``X Y DX DY (R)`` and the move that
    leaves it) read the shared part and the waypoint's tokens before them; every waypoint sits at
    the positions just after the shared part. Padding (from ``lengths[b]``) reads the shared part
    and itself. The mask is additive (``[B, 1, T, T]``, 0 or the dtype's minimum), so it works with
    any attention implementation. Training computes the same thing without the mask
    (:func:`markov_loss`); the mask is the reference it is tested against, and what reads a whole
    answer at once (``benchmarks/routelm.py``).
    """
    import torch

    b, n = starts.shape
    t = torch.arange(n)[None, :]
    k = torch.as_tensor(n_prompt)[:, None]
    pad = t >= torch.as_tensor(lengths)[:, None]
    prompt = t < k
    group = torch.cumsum(starts.long(), dim=1)
    group = torch.where(prompt, torch.zeros_like(group), group)
    group = torch.where(pad, -1 - t.expand(b, n), group)  # each padding token alone
    first = torch.cummax(torch.where(starts, t.expand(b, n), torch.zeros_like(group)), dim=1).values
    pos = torch.where(prompt | pad, torch.where(pad, torch.zeros_like(t), t), k + t - first)
    allowed = (group[:, None, :] == group[:, :, None]) | (group[:, None, :] == 0)
    allowed &= t[:, None, :] <= t[:, :, None]
    mask = torch.zeros((b, 1, n, n))
    mask.masked_fill_(~allowed[:, None], torch.finfo(mask.dtype).min)
    return mask, pos


def markov_loss(model, batch: dict):
    """Mean answer cross-entropy of a packed batch (:func:`ctmap.routelm.batches.pack_markov`) under
    Markov attention: the same loss as the whole answers read under :func:`markov_attention`,
    computed without the mask.

    The shared parts (query and route header) run once per answer and keep their key/value cache;
    the cache is gathered to every waypoint of the answer, and all waypoints of the batch then run
    as one batch of short sequences (``X Y DX DY (R)`` and the move), each at the positions just
    after its shared part. Attention costs the shared length per token instead of the answer's,
    there is no ``T x T`` mask, and logits are computed only where a label follows.
    """
    import torch

    ce = torch.nn.functional.cross_entropy
    out = model(input_ids=batch["prefix"], attention_mask=batch["prefix_mask"], use_cache=True)
    cache = out.cache
    cache.reorder_cache(batch["owner"])  # each waypoint reads its own answer's shared part
    keep = batch["keep"]  # group columns whose next token has a label
    extra = {"came_from": batch["came_from"]} if getattr(model, "previous", False) else {}
    if getattr(model, "visited", False):
        extra["visited"] = batch["visited"]
    if getattr(model, "trail", False):
        extra["trail"] = batch["trail"]
    g = model(input_ids=batch["groups"], attention_mask=batch["group_mask"], position_ids=batch["group_pos"],
              cache=cache, use_cache=True, logits_to_keep=keep, **extra)
    pl, gl = batch["prefix_labels"], batch["group_labels"]
    tot = ce(out.logits[:, :-1].flatten(0, 1).float(), pl[:, 1:].flatten(), ignore_index=-100, reduction="sum")
    tot = tot + ce(g.logits.flatten(0, 1).float(), gl[:, keep + 1].flatten(), ignore_index=-100, reduction="sum")
    return tot / ((pl[:, 1:] != -100).sum() + (gl[:, 1:] != -100).sum()).clamp(min=1)
