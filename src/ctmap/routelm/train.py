"""Training of the route language model on a dataset directory (``D/train.jsonl``).

:func:`train` fits a causal LM to the assistant answers of the chat records (the loss is the
next-token cross-entropy on the answer tokens only; the prompt is context). Two kinds of model:

* the default: the task tokenizer and a small GPT-2 trained from scratch (:mod:`.model`) on the
  compact form of each answer and on optimal sub-routes of it (:mod:`.targets`), the loss taken on
  the move, ``R`` and ``[EOS]`` tokens (the derived tokens are context);
* ``base_model=PATH``: a pretrained checkpoint on disk (any ``transformers`` causal LM with its
  tokenizer) fine-tuned with LoRA adapters through ``peft``; nothing is downloaded, and a path
  without weights is a clear ``InvalidInput`` error.

The output directory ``M/`` holds ``model/`` (``save_pretrained``), ``tokenizer.json`` (task
tokenizer) or ``hf_tokenizer/``, ``run.json`` (preset, seed, data hash, twin size, timings, final
losses), ``loss.csv`` and ``loss.png`` (the loss curve). While training, ``checkpoint.pt`` is written
atomically about once a minute and at each epoch end; running the same command again resumes from
it (a checkpoint of another configuration is refused, never mixed in). The final files appear only
when training ends, each written to a temporary name first and renamed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import InvalidInput, InvalidQuery
from ..fileio import read_jsonl
from ..routing.geometry import rasterize_polyline, validate_cells
from ..semantic.routetext import (ROUTE_HEADER_RSS, assistant_text, chat_record_problem, format_route_text,
                                  parse_route_text, route_text_cells, user_query)
from ..twin.model import Twin
from .batches import _batch_loss, _batches, _mean_loss
from .model import FLAGS, build_model, cosine_lr, get_preset, n_parameters, set_threads
from .pretrained import _hf_encoder, _load_base, _lora
from .targets import COMPACT_OBJECTIVES, Compactor, recovery_routes, training_routes
from .tokenizer import AGNOSTIC_SPAN, RouteTokenizer

CHECKPOINT_EVERY_S = 60.0
# Training is defined by its steps: a preset trains all its epochs whatever the machine's speed. The
# wall-clock cap is only a safety net, by default this many times the preset's time budget
# (Preset.max_minutes); when it fires, run.json says so ("capped", steps done of planned) and
# ``ctmap reproduce`` refuses to score the model unless asked (--allow-capped).
CAP_FACTOR = 4.0
PRESET_CAP = "preset"  # cap_minutes default: CAP_FACTOR x the preset's budget


# ---------------------------------------------------------------------- data
def file_hash(path) -> str:
    """SHA-256 of a file's bytes (hex), recorded so that a model names the data it saw."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _load_grid(twin):
    """(routing grid, twin_dir) of a Twin object or a twin directory."""
    if isinstance(twin, (str, Path)):
        return Twin.load(twin).grid(), str(Path(twin).resolve())
    return twin.grid(), None


def _read_area(twin, dataset_dir):
    """``(grid, twin_dir, records, train_file)`` of one training area: a twin and its dataset."""
    ds = Path(dataset_dir)
    train_file = ds / "train.jsonl" if ds.is_dir() else ds
    if not train_file.is_file():
        raise InvalidInput(f"dataset file {train_file} does not exist (make one with `ctmap dataset DIR --out D`)")
    records = read_jsonl(train_file, check=chat_record_problem)
    if not records:
        raise InvalidInput(f"{train_file} holds no records")
    grid, twin_dir = _load_grid(twin)
    return grid, twin_dir, records, train_file


ARCHITECTURE = ("n_layer", "n_head", "n_embd", "observe", "markov") + FLAGS


def _init_from(init_model, p):
    """``(path, TrainingRun, tokenizer, preset)`` of the trained model an adaptation starts from; the
    preset keeps its schedule and takes the architecture of that model (:data:`ARCHITECTURE`)."""
    from .decode.loading import TrainingRun

    path = Path(init_model)
    if not (path / "run.json").is_file() or not (path / "tokenizer.json").is_file():
        raise InvalidInput(f"{path} is not a trained route model of the task tokenizer (no run.json / "
                           "tokenizer.json): train one with `ctmap train`")
    run = TrainingRun.from_dict(json.loads((path / "run.json").read_text()))
    if not run.preset.get("agnostic"):
        raise InvalidQuery(f"{path} reads absolute coordinates of the twin it was trained on; only a map-agnostic "
                           "model (a preset with agnostic=True) can be adapted to another area")
    arch = {k: run.preset.get(k, False) for k in ARCHITECTURE}  # a flag left out of a run's preset is off
    return path, run, RouteTokenizer.load(path / "tokenizer.json"), dataclasses.replace(p, **arch)


# ---------------------------------------------------------------------- encoders
def _task_examples(records: list[dict], grid, preset, rng: np.random.Generator, augment: bool) -> list[dict]:
    """The examples the task model trains on: ``{"messages", "open", "route"}`` dicts.

    Each record's route (its answer's waypoints, rasterised) is compacted under the record's own
    objective (:class:`~ctmap.routelm.targets.Compactor`, segments within the record's waypoint
    spacing so the harness's jump check passes); with ``augment``, ``preset.augment`` stretches of
    the route and its reversal are added (:func:`~ctmap.routelm.targets.training_routes`), and
    ``preset.recover`` expert routes from cells off it (:func:`~ctmap.routelm.targets.recovery_routes`),
    each as a query of its own in the record's format (same system message, RSS column or not).
    ``open`` marks an answer that stops short of its goal (a recovery's first stretch; trained
    without ``[EOS]``); ``route`` is the compact route of a complete answer (else None), from which
    the decoder's learned bounds are taken.
    """
    compactors: dict = {}
    out = []
    for rec in records:
        meta = rec.get("meta", {})
        objective = meta.get("objective", "inverse-signal")
        spacing = float(meta.get("waypoint_spacing_m", 10.0) or 10.0) / grid.cell_size
        lam = float(meta["lam"]) if meta.get("lam") is not None else 1.0  # lam = 0 is a valid balanced weight
        key = (objective, spacing)
        if key not in compactors:
            compactors[key] = Compactor(grid, objective, preset.compact_tol, spacing, lam)
        compact = compactors[key]
        try:
            text = assistant_text(rec)
        except StopIteration:
            raise InvalidInput(f"record {rec.get('id')!r} has no assistant message to train on") from None
        if meta.get("teach_from") is not None:  # a walk of the model's own, then the expert's way on
            out.append(_walk_example(rec, grid, text, preset))
            continue
        cells = route_text_cells(text)
        if len(cells) < 2 or validate_cells(grid, cells) is not None:
            raise InvalidInput(f"record {rec.get('id')!r}: its route is not a valid route of this twin "
                               "(was the dataset made on another twin?)")
        with_rss = text.strip().startswith(ROUTE_HEADER_RSS) and grid.rss_dbm is not None
        system = [m for m in rec["messages"] if m.get("role") == "system"]
        more = augment and objective in COMPACT_OBJECTIVES
        parts = [(c, c[-1]) for c in training_routes(cells, preset.augment if more else 0, rng, reverse=more)]
        if more and preset.recover:
            parts += recovery_routes(grid, cells, preset.recover, rng, objective, lam=lam)
        for part, goal in parts:
            wp = compact(part)
            complete = tuple(wp[-1]) == tuple(int(v) for v in goal)
            rss = grid.rss_dbm[wp[:, 1], wp[:, 0]] if with_rss else None
            out.append({"messages": system + [{"role": "user", "content": user_query(wp[0], goal)},
                                              {"role": "assistant", "content": format_route_text(wp, rss)}],
                        "open": not complete, "route": wp if complete else None})
    return out


def _walk_example(rec: dict, grid, text: str, preset) -> dict:
    """The example of a rollout record (:mod:`ctmap.routelm.rollouts`): its waypoints as they are
    (the walk's are the model's own, not compacted), ``teach_from`` the first waypoint whose move is
    learned (:func:`~ctmap.routelm.batches.pack_markov`); the way on from there must be a valid route."""
    rid, j = rec.get("id"), rec["meta"]["teach_from"]
    if not preset.markov:
        raise InvalidInput(f"record {rid!r} is a rollout record (meta.teach_from), which only a Markov preset "
                           "(markov=True) learns from; use the default or agnostic preset")
    wp = parse_route_text(text)
    if not (isinstance(j, int) and 0 <= j < len(wp) - 1):
        raise InvalidInput(f"record {rid!r}: teach_from must be a waypoint index below the last "
                           f"({len(wp) - 1}), got {j!r}")
    if validate_cells(grid, rasterize_polyline(wp[j:])) is not None:
        raise InvalidInput(f"record {rid!r}: its way on from waypoint {j} is not a valid route of this twin "
                           "(was the record made on another twin?)")
    with_rss = text.strip().startswith(ROUTE_HEADER_RSS) and grid.rss_dbm is not None
    inside = (wp[:, 0] >= 0) & (wp[:, 0] < grid.nx) & (wp[:, 1] >= 0) & (wp[:, 1] < grid.ny)
    if with_rss and not inside.all():
        raise InvalidInput(f"record {rid!r}: a waypoint of its walk lies off the twin")
    rss = grid.rss_dbm[wp[:, 1], wp[:, 0]] if with_rss else None
    system = [m for m in rec["messages"] if m.get("role") == "system"]
    return {"messages": system + [{"role": "user", "content": user_query(wp[0], wp[-1])},
                                  {"role": "assistant", "content": format_route_text(wp, rss)}],
            "open": False, "route": None, "teach_from": j}


def _encode_example(tok: RouteTokenizer, example: dict) -> tuple[list[int], int]:
    """``(ids, n_prompt)`` of a training example; an ``open`` answer (cut short) loses its ``[EOS]``."""
    ids, k = tok.encode_record({"messages": example["messages"]})
    return (ids[:-1], k) if example["open"] else (ids, k)


def _max_step(records: list[dict], cell_size: float) -> int:
    """The tokenizer's longest move (cells): the records' waypoint spacing, at least one cell."""
    spacing = max(float(r.get("meta", {}).get("waypoint_spacing_m", 10.0) or 10.0) for r in records)
    return max(1, int(np.floor(spacing / cell_size + 1e-9)))


def _segment_stats(waypoints: list[np.ndarray]) -> tuple[float, float]:
    """``(max_segment, detour)`` of the training targets.

    ``max_segment``: the longest Euclidean step between consecutive waypoints (cells); ``detour``:
    the largest ratio of a route's segment count to its lower bound ``ceil(|end - start| /
    max_segment)``. The constrained decoder uses both as learned bounds.
    """
    wps = [w for w in waypoints if len(w) > 1]
    seg = max([float(np.hypot(*np.diff(w, axis=0).T).max()) for w in wps] or [1.0])
    seg = max(seg, float(np.sqrt(2.0)))
    ratio = max([(len(w) - 1) / max(1.0, np.ceil(np.hypot(*(w[-1] - w[0])) / seg)) for w in wps] or [1.0])
    return seg, float(ratio)


def _features(grid, p) -> tuple | None:
    """The twin's observations for an observing preset, ``(cell features, walkable mask)`` (None otherwise)."""
    if not p.observe:
        return None
    if grid.rss_dbm is None:
        raise InvalidInput("this preset observes the signal map, but the twin has no RSS map; "
                           "ray-trace the twin first (ctmap build)")
    from .observe import cell_features  # lazy: pulls torch

    return cell_features(grid.walkable, grid.rss_dbm), grid.walkable


# ---------------------------------------------------------------------- training
def train(twin, dataset_dir, out_dir, preset: str = "default", *, base_model=None, seed: int = 0,
          threads: int | None = None, progress: Callable[[str], None] | None = None,
          cap_minutes: float | None | str = PRESET_CAP, also=(), init_model=None) -> dict:
    """Train a route model on ``dataset_dir/train.jsonl`` and write it to ``out_dir``.

    Parameters
    ----------
    twin : the Twin (or its directory) the dataset was made on; fixes the coordinate vocabulary.
    dataset_dir : directory with ``train.jsonl`` (chat records of :mod:`ctmap.semantic.dataset`).
    out_dir : the model directory ``M`` (created; resumed when it holds a checkpoint of this run).
    preset : ``"tiny"`` or ``"default"`` (:data:`ctmap.routelm.model.PRESETS`).
    base_model : path of a local pretrained checkpoint to fine-tune with LoRA instead.
    seed : seed of initialisation, batching and the validation split.
    threads : PyTorch CPU threads, at most 2 (``None``: the preset's, :class:`~ctmap.routelm.model.Preset`).
    progress : callable receiving progress lines (default: stderr).
    cap_minutes : the wall-clock safety net, minutes (default :data:`CAP_FACTOR` x the preset's
        ``max_minutes``; None: none). An execution setting like ``threads``, so not part of the run's
        configuration hash: the preset's steps define the model, and a run that stops on the cap is
        an unfinished model, recorded as such (``capped``).
    also : more training areas, ``(twin, dataset_dir)`` pairs (map-agnostic presets only): their
        training records join the first area's, every batch drawn from one area and read with that
        area's observations; the held-out records come from the first area.
    init_model : a trained map-agnostic model directory to start from (adaptation to the area of
        ``twin``): its tokenizer and weights, its architecture; the preset gives the schedule
        (``adapt``: a few minutes).

    Returns the run record (also ``out_dir/run.json``): ``preset``, ``data_sha256``, ``n_train``,
    ``n_val``, ``n_params``, ``train_seconds``, ``first_loss``, ``final_loss``, ``val_loss`` (per
    epoch), ``steps`` (done) and ``steps_planned``, ``capped`` (stopped on the safety net before its
    last step; ``stopped_on_time`` is the former name), ``cap_minutes``, ...
    """
    import torch  # lazy: pulls torch

    say = progress or (lambda s: print(s, file=sys.stderr, flush=True))
    p = get_preset(preset)
    if (p.agnostic or p.sight or p.move_features) and not p.observe:
        raise InvalidQuery("a map-agnostic preset (agnostic=True), or one with sight or move features, must "
                           "observe the twin (observe=True)")
    if p.previous and not p.move_features:
        raise InvalidQuery("previous=True is a move feature: it needs move_features=True")
    cap = p.max_minutes * CAP_FACTOR if cap_minutes == PRESET_CAP else cap_minutes
    if cap is not None and not float(cap) > 0:
        raise InvalidInput(f"the training time cap must be a positive number of minutes (or none), got {cap}")
    threads = p.threads if threads is None else int(threads)
    set_threads(threads)
    grid, twin_dir, records, train_file = _read_area(twin, dataset_dir)
    more = [_read_area(t, d) for t, d in also]
    every_area = [(grid, twin_dir, records, train_file)] + more
    init = _init_from(init_model, p) if init_model else None
    if init:
        p = init[3]
    if (more or init) and base_model:
        raise InvalidQuery("more training areas and adaptation are for the task model, not a --base-model")
    if more and not p.agnostic:
        raise InvalidQuery("training on several areas needs a map-agnostic preset (agnostic=True)")
    ny, nx = grid.shape
    out = Path(out_dir)
    config = {"preset_name": preset if isinstance(preset, str) else "custom", "preset": p.to_dict(),
              "seed": int(seed), "data_sha256": file_hash(train_file), "nx": nx, "ny": ny,
              "base_model": str(Path(base_model).resolve()) if base_model else None}
    if more:
        config["also"] = [{"data_sha256": file_hash(f), "nx": g.shape[1], "ny": g.shape[0]} for g, _, _, f in more]
    if init:
        config["init_model"] = init[1].raw.get("config_hash") or str(init[0].resolve())
    if p.observe and not base_model:
        from .observe import VERSION  # lazy: pulls torch

        config["observe_version"] = VERSION
    config_hash = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:16]
    run_file = out / "run.json"
    if run_file.is_file():
        done = json.loads(run_file.read_text())
        if done.get("config_hash") == config_hash:
            say(f"{out}: already trained with this configuration (run.json); nothing to do")
            done.setdefault("capped", bool(done.get("stopped_on_time")))  # a run.json of before the name
            return done
        raise InvalidInput(f"{out} holds a model trained with another configuration; choose a new --out")
    out.mkdir(parents=True, exist_ok=True)

    # encode: the validation records are held out before any augmentation
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(records))
    n_val = len(records) // 20 if len(records) >= 40 else 0
    val_recs, tr_recs = [records[i] for i in order[:n_val]], [records[i] for i in order[n_val:]]
    max_segment = detour = val_from = tr_from = None
    if base_model:
        if any(r.get("meta", {}).get("teach_from") is not None for r in records):
            raise InvalidInput("rollout records (meta.teach_from) train the task model's Markov presets, "
                               "not a pretrained base model")
        model, hf_tok = _load_base(base_model)
        model = _lora(model)
        val, tr = _hf_encoder(hf_tok, val_recs), _hf_encoder(hf_tok, tr_recs)
        pad_id, tok = hf_tok.pad_token_id, None
    else:
        every = [r for _, _, recs, _ in every_area for r in recs]
        step = max(_max_step(recs, g.cell_size) for g, _, recs, _ in every_area)
        if init and init[2].max_step < step:
            raise InvalidInput(f"the dataset's waypoint spacing ({step} cells) is longer than the longest move of "
                               f"{init[0]} ({init[2].max_step} cells): build it with a spacing of at most that")
        span = (max(AGNOSTIC_SPAN, *(n for g, *_ in every_area for n in g.shape)),) * 2 if p.agnostic else (nx, ny)
        tok = init[2] if init else RouteTokenizer.build(every, *span, max_step=step)
        say(f"compacting {len(every)} target routes" + (f" (+{p.augment} sub-routes and the reversal of each)"
                                                        if p.augment else "")
            + (f" of {1 + len(more)} areas" if more else ""))
        ex_val = _task_examples(val_recs, grid, p, rng, augment=False)
        ex_tr = _task_examples(tr_recs, grid, p, rng, augment=True)
        area_of = [0] * len(ex_tr)
        for a, (g, _, recs, _) in enumerate(more, 1):
            ex = _task_examples(recs, g, p, rng, augment=True)
            ex_tr += ex
            area_of += [a] * len(ex)
        enc = [_encode_example(tok, ex) for ex in ex_val + ex_tr]
        val, tr = enc[:len(ex_val)], enc[len(ex_val):]
        val_from, tr_from = ([ex.get("teach_from", 0) for ex in e] for e in (ex_val, ex_tr))
        pad_id, model = tok.pad_id, None
        max_segment, detour = _segment_stats([ex["route"] for ex in ex_val + ex_tr if ex["route"] is not None])
    seqs = val + tr
    max_len = max(len(s) for s, _ in seqs)
    answer_rss = tok is not None and 2 * sum(s[k] == tok.hdr_rss_id for s, k in seqs) > len(seqs)
    no_loss = tok.derived_ranges if tok is not None else None
    waypoint_start = tok.waypoint_start if tok is not None and p.markov else None
    feats = [_features(g, p) for g, *_ in every_area] if tok is not None else [None]
    if model is None and init:
        from .decode.loading import read_task_model

        model = read_task_model(init[0], init[1], tok)
        model.set_features(*feats[0])
        if max_len > model.config.n_positions:
            raise InvalidInput(f"the longest training sequence has {max_len} tokens, more than the "
                               f"{model.config.n_positions} that {init[0]} reads: use shorter routes")
    elif model is None:
        model = build_model(tok, p, n_positions=int(max_len * 3 + 64), seed=seed, features=feats[0])
    model.train()
    params = [q for q in model.parameters() if q.requires_grad]
    opt = torch.optim.AdamW(params, lr=p.lr, weight_decay=p.weight_decay, betas=(0.9, 0.98))
    areas = [[i for i, a in enumerate(area_of) if a == k] for k in range(len(feats))] if more else None
    steps_per_epoch = (sum(-(-len(ix) // p.batch_size) for ix in areas) if more
                       else -(-len(tr) // p.batch_size))
    total = steps_per_epoch * p.epochs
    state = {"epoch": 0, "step": 0, "losses": [], "val_loss": [], "elapsed": 0.0}
    ckpt = out / "checkpoint.pt"
    if ckpt.is_file():
        saved = torch.load(ckpt, weights_only=False)
        if saved.get("config_hash") != config_hash:
            raise InvalidInput(f"{ckpt} is a checkpoint of another configuration; choose a new --out")
        model.load_state_dict(saved["model"])
        opt.load_state_dict(saved["optimizer"])
        state = saved["state"]
        say(f"resuming from {ckpt}: epoch {state['epoch']}, step {state['step']}/{total}")
    say(f"training {n_parameters(model):,} parameters on {len(tr)} examples from {len(tr_recs)} records "
        f"({n_val} records held out), "
        f"{p.epochs} epochs x {steps_per_epoch} steps, max {max_len} tokens")

    def save_ckpt():
        tmp = ckpt.with_suffix(".tmp")
        torch.save({"config_hash": config_hash, "model": model.state_dict(), "optimizer": opt.state_dict(),
                    "state": state}, tmp)
        os.replace(tmp, ckpt)

    t0 = time.time() - state["elapsed"]
    last_say = last_ckpt = time.time()
    capped = False
    lengths = [len(s) for s, _ in tr]
    while state["epoch"] < p.epochs and not capped:
        brng = np.random.default_rng(seed * 1000 + state["epoch"])
        batches = _area_batches(areas, lengths, p.batch_size, brng) if more else _batches(lengths, p.batch_size, brng)
        done_in_epoch = state["step"] - state["epoch"] * steps_per_epoch
        for b in batches[done_in_epoch:]:
            for g in opt.param_groups:
                g["lr"] = p.lr * cosine_lr(state["step"], total, p.warmup)  # by steps alone: no clock
            if more:  # one area per batch, read with its own observations
                model.set_features(*feats[area_of[b[0]]])
            loss = _batch_loss(model, [tr[i] for i in b], pad_id, no_loss, waypoint_start,
                               [tr_from[i] for i in b] if tr_from else None)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            state["losses"].append(float(loss.detach()))
            state["step"] += 1
            now = time.time()
            state["elapsed"] = now - t0
            if now - last_say > 10 or state["step"] == 1:
                eta = state["elapsed"] / state["step"] * (total - state["step"])
                say(f"epoch {state['epoch'] + 1}/{p.epochs} step {state['step']}/{total} "
                    f"loss {np.mean(state['losses'][-20:]):.3f} elapsed {state['elapsed']:.0f}s eta {eta:.0f}s")
                last_say = now
            if now - last_ckpt > CHECKPOINT_EVERY_S:
                save_ckpt()
                last_ckpt = now
            if cap is not None and state["elapsed"] > cap * 60 and state["step"] < total:
                capped = True
                say(f"stopping on the safety cap ({cap:g} min) at step {state['step']} of {total}: an unfinished "
                    "model (run.json says capped; ctmap reproduce refuses it unless --allow-capped)")
                break
        else:
            state["epoch"] += 1
            if more:
                model.set_features(*feats[0])
            if val:
                state["val_loss"].append(_mean_loss(model, val, pad_id, p.batch_size, no_loss, waypoint_start,
                                                            val_from))
            save_ckpt()
            last_ckpt = time.time()
    train_seconds = time.time() - t0

    # final files: each to a temporary name, then renamed
    mdir, tmpdir = out / "model", out / "model.tmp"
    shutil.rmtree(tmpdir, ignore_errors=True)
    model.save_pretrained(tmpdir)
    if mdir.exists():
        shutil.rmtree(mdir)
    os.replace(tmpdir, mdir)
    if tok is not None:
        tok.save(out / "tokenizer.json.tmp")
        os.replace(out / "tokenizer.json.tmp", out / "tokenizer.json")
    else:
        hf_tok.save_pretrained(out / "hf_tokenizer")
    losses = state["losses"]
    k = max(1, min(20, len(losses) // 10))
    run = {"kind": "ctmap-routelm", "config_hash": config_hash, **config,
           "twin_dir": twin_dir, "n_train": len(tr_recs), "n_examples": len(tr), "n_val": n_val, "n_params": n_parameters(model),
           "max_tokens": max_len, "n_positions": int(getattr(model.config, "n_positions", max_len * 3)),
           "answer_rss": bool(answer_rss), "observe": bool(p.observe and tok is not None), "max_segment": max_segment, "detour": detour, "steps": state["step"], "steps_planned": total, "epochs_done": state["epoch"],
           "train_seconds": round(train_seconds, 1), "capped": capped, "stopped_on_time": capped,
           "cap_minutes": cap,
           "first_loss": float(np.mean(losses[:k])), "final_loss": float(np.mean(losses[-k:])),
           "val_loss": state["val_loss"], "threads": threads,
           "also": [{"twin_dir": d, "n_train": len(recs)} for _, d, recs, _ in more],
           "init_model": str(init[0].resolve()) if init else None}
    _write_loss_files(out, losses, state["val_loss"], steps_per_epoch)
    (out / "run.json.tmp").write_text(json.dumps(run, indent=1))
    os.replace(out / "run.json.tmp", run_file)
    ckpt.unlink(missing_ok=True)
    say(f"trained in {train_seconds:.0f}s: loss {run['first_loss']:.3f} -> {run['final_loss']:.3f}; wrote {out}")
    return run


def _area_batches(areas: list[list[int]], lengths: list[int], batch_size: int, rng) -> list[list[int]]:
    """Shuffled batches of several areas' examples (indices into ``lengths``), each from one area."""
    out = []
    for ix in areas:
        out += [[ix[j] for j in b] for b in _batches([lengths[i] for i in ix], batch_size, rng)]
    rng.shuffle(out)
    return out


def _write_loss_files(out: Path, losses: list[float], val_loss: list[float], steps_per_epoch: int) -> None:
    """``loss.csv`` (step, loss) and ``loss.png`` (training loss per step, validation loss per epoch)."""
    with open(out / "loss.csv.tmp", "w") as fh:
        fh.write("step,train_loss\n")
        fh.writelines(f"{i + 1},{v:.5f}\n" for i, v in enumerate(losses))
    os.replace(out / "loss.csv.tmp", out / "loss.csv")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    steps = np.arange(1, len(losses) + 1)
    ax.plot(steps, losses, lw=0.6, alpha=0.5, label="train (per step)")
    if len(losses) >= 10:
        w = max(2, len(losses) // 50)
        ax.plot(steps[w - 1:], np.convolve(losses, np.ones(w) / w, mode="valid"), lw=1.5, label=f"train ({w}-step mean)")
    if val_loss:
        ax.plot(np.arange(1, len(val_loss) + 1) * steps_per_epoch, val_loss, "o-", ms=3, label="held-out (per epoch)")
    ax.set_xlabel("optimizer step")
    ax.set_ylabel("cross-entropy (nats / answer token)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "loss.tmp.png")
    plt.close(fig)
    os.replace(out / "loss.tmp.png", out / "loss.png")

