"""Batches of the route model's training: shuffled length-sorted batches, padding, packing, losses.

:func:`_batches` draws the batches, :func:`_collate` pads ``(ids, n_prompt)`` pairs into the
model's keyword arguments (causal, or Markov attention's mask and positions), :func:`pack_markov`
packs a batch for :func:`ctmap.routelm.model.markov_loss` (each query once, the waypoints as a batch
of short sequences), :func:`_batch_loss` / :func:`_mean_loss` are the loss of a batch and the
held-out mean. PyTorch is imported lazily.
"""

from __future__ import annotations

import numpy as np

from .model import markov_attention, markov_loss
from .trail import trail_patches


def _batches(lengths: list[int], batch_size: int, rng: np.random.Generator) -> list[list[int]]:
    """Shuffled batches of record indices, each drawn from a length-sorted pool to limit padding."""
    idx = rng.permutation(len(lengths))
    pool = batch_size * 16
    out = []
    for i in range(0, len(idx), pool):
        chunk = sorted(idx[i:i + pool], key=lambda j: lengths[j])
        out += [chunk[k:k + batch_size] for k in range(0, len(chunk), batch_size)]
    rng.shuffle(out)
    return out


def _collate(seqs: list[tuple[list[int], int]], pad_id: int, no_loss: list[tuple[int, int]] | None = None,
             waypoint_start=None) -> dict:
    """Pad ``(ids, n_prompt)`` pairs into the model's keyword arguments: ``input_ids``,
    ``attention_mask``, ``labels`` (and ``position_ids`` with ``waypoint_start``).

    Labels are -100 (no loss) on the prompt, the padding, and token ids in the ``no_loss`` ranges
    ``[lo, hi)`` (the derived ``X Y DX DY`` tokens of the task tokenizer, which no decoder asks the
    model for). ``waypoint_start`` (ids tensor -> bool tensor, True at each waypoint's first token)
    gives the Markov attention of :func:`ctmap.routelm.model.markov_attention` instead of the causal one.
    """
    import torch  # lazy: pulls torch

    n = max(len(s) for s, _ in seqs)
    ids = torch.full((len(seqs), n), pad_id, dtype=torch.long)
    att = torch.zeros((len(seqs), n), dtype=torch.long)
    lab = torch.full((len(seqs), n), -100, dtype=torch.long)
    for i, (s, k) in enumerate(seqs):
        ids[i, :len(s)] = torch.tensor(s)
        att[i, :len(s)] = 1
        lab[i, k:len(s)] = torch.tensor(s[k:])
    for lo, hi in no_loss or ():
        lab[(lab >= lo) & (lab < hi)] = -100
    if waypoint_start is None:
        return {"input_ids": ids, "attention_mask": att, "labels": lab}
    shared = [k + 1 for _, k in seqs]  # the query and the route header: read by every waypoint
    answer = (att > 0) & (torch.arange(n)[None, :] >= torch.tensor(shared)[:, None])
    mask, pos = markov_attention(waypoint_start(ids) & answer, shared, [len(s) for s, _ in seqs])
    return {"input_ids": ids, "attention_mask": mask, "position_ids": pos, "labels": lab}


def pack_markov(seqs: list[tuple[list[int], int]], pad_id: int, no_loss: list[tuple[int, int]] | None,
                waypoint_start, taught_from: list[int] | None = None, trail_of: tuple | None = None) -> dict:
    """``(ids, n_prompt)`` pairs as the packed batch of :func:`ctmap.routelm.model.markov_loss`.

    Each answer splits into its shared part (the prompt and the route header) and its waypoint
    groups (from each ``X`` token, ``waypoint_start``, to the next). ``prefix`` / ``prefix_mask`` /
    ``prefix_labels``: the shared parts, right-padded (labels from ``n_prompt`` on, as in
    :func:`_collate`); ``groups`` / ``group_labels``: every group of the batch, right-padded;
    ``owner``: the answer of each group; ``group_mask``: the shared part of its owner and the
    group's own tokens; ``group_pos``: positions after the shared part; ``keep``: the group columns
    whose next token carries a label; ``came_from``: the move token into each group's waypoint
    (the last token of the group before it; -1 for an answer's start); ``visited``: the ``X`` and ``Y``
    tokens of the answer's waypoints before each group's (``[groups, K, 2]``, padded with -1). A label on a group's first
    token would be predicted across groups, which Markov attention does not allow: it is refused
    (the tokenizer's ``X`` is derived).

    ``taught_from`` (one per answer, default 0): the index of the first waypoint whose group carries
    labels; the groups before it are read as the way so far (each later group's ``visited`` and
    ``came_from``) but not learned. A walk of the model's own followed by the expert's way on from
    its last waypoint (:mod:`ctmap.routelm.rollouts`) teaches the move out of the model's own state,
    not the moves that led it there.

    ``trail_of`` (``(x0, y0, reach)``: the tokenizer's first ``X`` and ``Y`` ids and its longest move,
    for a model with ``Preset.trail``): also ``trail``, each group's patch of the route so far
    (``[groups, 2 reach + 1, 2 reach + 1]`` bool, :func:`ctmap.routelm.trail.trail_patches`).
    """
    import torch  # lazy: pulls torch

    pre, groups, owner, came_from, visited, label_at, patches = [], [], [], [], [], [], []
    for b, (s, k) in enumerate(seqs):
        ids = np.asarray(s)
        cut = k + 1 + np.flatnonzero(np.asarray(waypoint_start(ids[k + 1:]), bool))
        if len(cut) == 0 or cut[0] != k + 1:
            raise ValueError("an answer must start with a waypoint right after its route header")
        pre.append((s[:k + 1], k))
        skip = taught_from[b] if taught_from is not None else 0
        for g, (a, z) in enumerate(zip(cut, list(cut[1:]) + [len(s)])):
            groups.append(s[a:z])
            label_at.append(0 if g >= skip else z - a)  # no label before the first taught waypoint
            owner.append(b)
            came_from.append(s[a - 1] if a > k + 1 else -1)  # the move that ended the group before
            visited.append([(s[c], s[c + 1]) for c in cut if c < a])  # the X, Y tokens of the waypoints before it
        if trail_of is not None:
            x0, y0, reach = trail_of
            patches.append(trail_patches([(s[c] - x0, s[c + 1] - y0) for c in cut], reach))

    def labelled(rows, first):
        n = max(len(r) for r in rows)
        ids = torch.full((len(rows), n), pad_id, dtype=torch.long)
        lab = torch.full((len(rows), n), -100, dtype=torch.long)
        for i, r in enumerate(rows):
            ids[i, :len(r)] = torch.tensor(r)
            lab[i, first[i]:len(r)] = torch.tensor(r[first[i]:])
        for lo, hi in no_loss or ():
            lab[(lab >= lo) & (lab < hi)] = -100
        return ids, lab

    prefix, prefix_labels = labelled([r for r, _ in pre], [k for _, k in pre])
    grp, group_labels = labelled(groups, label_at)
    if bool((group_labels[:, 0] != -100).any()):
        raise ValueError("a waypoint's first token carries a label: it cannot be learned under Markov attention")
    n_pre = torch.tensor([len(r) for r, _ in pre])
    own = torch.tensor(owner)
    g_len = torch.tensor([len(g) for g in groups])
    cols = torch.arange(grp.shape[1])
    group_mask = torch.cat([torch.arange(prefix.shape[1])[None, :] < n_pre[own][:, None],
                            cols[None, :] < g_len[:, None]], dim=1).long()
    extra = {"trail": torch.from_numpy(np.concatenate(patches))} if trail_of is not None else {}
    return {**extra, "prefix": prefix, "prefix_mask": (torch.arange(prefix.shape[1])[None, :] < n_pre[:, None]).long(),
            "prefix_labels": prefix_labels, "groups": grp, "group_labels": group_labels, "owner": own,
            "group_mask": group_mask, "group_pos": n_pre[own][:, None] + cols[None, :],
            "came_from": torch.tensor(came_from), "visited": _padded_cells(visited),
            "keep": torch.nonzero((group_labels[:, 1:] != -100).any(dim=0)).flatten()}


def _padded_cells(rows: list[list[tuple[int, int]]]):
    """``[n, K, 2]`` long tensor of each row's ``(X token, Y token)`` pairs, right-padded with -1."""
    import torch  # lazy: pulls torch

    out = torch.full((len(rows), max([1] + [len(r) for r in rows]), 2), -1, dtype=torch.long)
    for i, r in enumerate(rows):
        if r:
            out[i, :len(r)] = torch.tensor(r)
    return out


def _trail_of(model) -> tuple | None:
    """:func:`pack_markov`'s ``trail_of`` for ``model`` (None unless it reads the trail)."""
    return (model.x0, model.y0, model.reach) if getattr(model, "trail", False) else None


def _batch_loss(model, seqs, pad_id: int, no_loss=None, waypoint_start=None, taught_from=None):
    """The training loss of ``seqs``: packed Markov attention with ``waypoint_start`` (``taught_from``:
    :func:`pack_markov`), else causal."""
    if waypoint_start is not None:
        return markov_loss(model, pack_markov(seqs, pad_id, no_loss, waypoint_start, taught_from, _trail_of(model)))
    return model(**_collate(seqs, pad_id, no_loss)).loss


def _mean_loss(model, seqs, pad_id: int, batch_size: int, no_loss=None, waypoint_start=None,
               taught_from=None) -> float:
    """Token-weighted mean answer loss of ``seqs`` (no gradient; ``taught_from``: :func:`pack_markov`)."""
    import torch  # lazy: pulls torch

    tot, n = 0.0, 0
    model.eval()
    with torch.no_grad():
        for i in range(0, len(seqs), batch_size):
            part = seqs[i:i + batch_size]
            if waypoint_start is not None:
                batch = pack_markov(part, pad_id, no_loss, waypoint_start,
                                    taught_from[i:i + batch_size] if taught_from else None, _trail_of(model))
                k = int((batch["prefix_labels"][:, 1:] != -100).sum() + (batch["group_labels"][:, 1:] != -100).sum())
                loss = markov_loss(model, batch)
            else:
                batch = _collate(part, pad_id, no_loss)
                k = int((batch["labels"][:, 1:] != -100).sum())
                loss = model(**batch).loss
            tot += float(loss) * k
            n += k
    model.train()
    return tot / max(1, n)
