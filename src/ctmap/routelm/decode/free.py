"""Free decoding (``decoding="free"``): the model's argmax, nothing checked (the harness judges).

:func:`decode_free` (the task tokenizer, contexts ``route`` and ``step``) and :func:`_hf_generate`
(a LoRA-tuned pretrained model: text in, text out); :func:`free_texts` is the strategy.
"""

from __future__ import annotations

import numpy as np

from ..pretrained import chat_prompt_text
from .loading import RouteModel
from .options import DecodeOptions, Query
from .reader import _Reader, _Stepper
from .search import _answer_budget, _waypoint_budget, _waypoint_ids


def decode_free(rm: RouteModel, prompt: list[int], start, end, max_new: int | None = None,
                prompt_at=None, stop_on_repeat: bool = True, rss_dbm=None) -> list[int]:
    """Greedy generation over the whole vocabulary until ``[EOS]`` or the context is full.

    The model writes the moves (and the ``R`` values, unless ``rss_dbm``); the decoder writes the derived tokens, as in
    training: the start's ``X Y DX DY`` after the header, and after every move the ``X Y`` it leads
    to and the ``DX DY`` offset to ``end`` (the query's destination). A move that leaves the grid
    ends the answer there (the harness then judges the unfinished route). With ``prompt_at``
    (context ``step``, :class:`_Reader`) the model is asked afresh from each waypoint; the answer
    ends when a move reaches ``end`` or the model writes something other than a move, within the
    waypoint budget of :func:`_waypoint_budget`.

    ``rss_dbm`` (the twin's RSS map, given for a model that observes the twin): in an answer with
    RSS the decoder writes each waypoint's ``R`` from the twin, as the constrained decoders do and as
    the training answers hold it, and the model chooses each move after it. Such a model adds its
    move features where a move is chosen next, after a waypoint's ``R`` or after its ``DY`` when no
    ``R`` follows; asked to write the ``R`` itself, it was read at the ``DY`` as if a move came next
    and mostly wrote a move there, from a slot where it was trained to expect the ``R`` (measured:
    95 % of the waypoints of free answers had no ``R``).

    With ``stop_on_repeat`` (the default) a move back onto a waypoint already on the route ends the
    answer there, that waypoint written (with its ``R``): a valid route repeats no cell
    (``DESIGN.md``), so the answer is invalid whatever would follow. Success, coverage, optimality
    and edit distance are what they were when it ran on to its budget; only the failure reason can
    change (``wrong_endpoints`` for a route that used to loop back to its destination, ``loop``).
    Such a walker mostly goes round until its budget, so this saves the time of every looping answer.
    Waypoint decoding reads the whole walk (``stop_on_repeat=False``: what comes after a loop matters
    there).
    """
    tok = rm.tok
    nx, ny = rm.bounds
    st = _Stepper(rm.model)
    cache, lp = st.start(prompt)
    t = int(np.argmax(lp))
    out = [t] if t in (tok.hdr_rss_id, tok.hdr_xy_id) else [tok.hdr_rss_id]
    pos = (int(start[0]), int(start[1]))
    rss = rss_dbm if out[0] == tok.hdr_rss_id else None  # the decoder writes the R (see above)

    def waypoint(p, prev=None):  # as the constrained decoders write it
        return _waypoint_ids(tok, p[0], p[1], prev, end, rss, rss is not None)

    if prompt_at is not None:
        return _free_stepwise(rm, _Reader(rm, prompt, prompt_at), out[0], pos, end, stop_on_repeat, waypoint)
    budget = min(max_new or _answer_budget(rm), rm.n_positions - len(prompt))
    feed = out + waypoint(pos)
    out = feed[:]
    seen, repeated = {pos}, False
    while len(out) < budget:
        lp = st.feed(cache, feed)
        t = int(np.argmax(lp))
        feed = [t]
        if repeated:  # the repeated waypoint's R, if the model writes one, then the end
            return out + [t] if tok.kind(t) == "r" else out
        if tok.kind(t) == "m":
            dx, dy = tok.move(t)
            nxt = (pos[0] + dx, pos[1] + dy)
            if not (0 <= nxt[0] < nx and 0 <= nxt[1] < ny):
                break
            pos = nxt
            feed = waypoint(pos, prev=(pos[0] - dx, pos[1] - dy))
            repeated = stop_on_repeat and (dx, dy) != (0, 0) and pos in seen
            seen.add(pos)
        out += feed
        if t == tok.eos_id or len(prompt) + len(out) >= rm.n_positions:
            break
    return out


def _free_stepwise(rm: RouteModel, reader: _Reader, hdr: int, pos, end, stop_on_repeat: bool, waypoint) -> list[int]:
    """Free generation in context ``step``: at each waypoint, the model's argmax move, then (when it
    writes RSS itself) its argmax ``R`` read at the waypoint reached, then the next move from there
    (until a waypoint repeats, with ``stop_on_repeat``); ``waypoint(cell, prev)``: the waypoint's
    tokens as the decoder writes them (with the twin's ``R`` when it writes it: :func:`decode_free`)."""
    tok = rm.tok
    nx, ny = rm.bounds
    end = (int(end[0]), int(end[1]))
    head = [hdr] + waypoint(pos)
    rss = hdr == tok.hdr_rss_id and tok.kind(head[-1]) != "r"  # the model writes the R
    if rss:  # the start's R
        r = int(np.argmax(reader.begin(head)[1]))
        head += [r] if tok.kind(r) == "r" else []
    out = head
    lp = reader.begin(head)[1]
    path = [tuple(pos)]  # the waypoints so far (a model with Preset.visited reads them)
    for _ in range(_waypoint_budget(rm, pos, end)):
        t = int(np.argmax(lp))
        if tok.kind(t) != "m":
            break
        dx, dy = tok.move(t)
        nxt = (pos[0] + dx, pos[1] + dy)
        if not (0 <= nxt[0] < nx and 0 <= nxt[1] < ny) or (dx, dy) == (0, 0):
            break
        ids = waypoint(nxt, prev=pos)
        if rss:
            r = int(np.argmax(reader.after(None, ids, nxt, path)))
            ids += [r] if tok.kind(r) == "r" else []
        out += ids
        pos = nxt
        if pos == end or (stop_on_repeat and pos in path):
            break
        lp = reader.after(None, ids, pos, path)
        path.append(pos)
    return out + [tok.eos_id]


def _hf_generate(rm: RouteModel, messages: list[dict], system: bool) -> str:
    """Greedy text generation of a LoRA-tuned pretrained model."""
    import torch  # lazy: pulls torch

    enc = rm.hf_tok(chat_prompt_text(rm.hf_tok, messages, system=system), return_tensors="pt",
                    add_special_tokens=False)
    max_new = int(512 if rm.run.max_tokens is None else rm.run.max_tokens)
    with torch.no_grad():
        out = rm.model.generate(**enc, max_new_tokens=max_new, do_sample=False, pad_token_id=rm.hf_tok.pad_token_id)
    return rm.hf_tok.decode(out[0, enc["input_ids"].shape[1]:], skip_special_tokens=True)


def free_text(rm: RouteModel, q: Query, opts: DecodeOptions, stop_on_repeat: bool = True) -> str:
    """The model's free answer to ``q`` as a route text (also what waypoint decoding starts from);
    ``stop_on_repeat``: :func:`decode_free`."""
    if rm.tok is None:  # pretrained + LoRA: text in, text out
        return _hf_generate(rm, q.messages, opts.system)
    rss = q.twin.rss_dbm if rm.observes and q.twin is not None else None
    return rm.tok.decode_route(decode_free(rm, q.prompt, q.start, q.end, prompt_at=q.prompt_at,
                                           stop_on_repeat=stop_on_repeat, rss_dbm=rss))


def free_texts(rm: RouteModel, q: Query, opts: DecodeOptions) -> list[str]:
    """The strategy of ``decoding="free"``: the free answer, unchecked."""
    return [free_text(rm, q, opts)]
