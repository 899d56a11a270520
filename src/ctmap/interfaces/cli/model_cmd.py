"""``ctmap train`` and ``ctmap predict``: the route language model from the command line."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ...errors import InvalidQuery
from ...fileio import read_jsonl, write_atomic
from .common import guard


def train_cmd(
    twin_dir: Path = typer.Argument(..., help="twin directory the dataset was made on"),
    dataset: Path = typer.Argument(..., help="dataset directory D (with train.jsonl)"),
    out: Path = typer.Option(..., "--out", help="model directory M to write (resumed if it holds a checkpoint)"),
    preset: str = typer.Option("default", "--preset", help="tiny (tests, < 1 min), default (the benchmark model), agnostic (the same, map-agnostic "
                                       "with sight: reads any twin, trains with --also), agnostic-trail (agnostic with the "
                                       "trail, the exact memory of the route so far) or adapt (--init-model: a few minutes)"),
    base_model: Path = typer.Option(None, "--base-model", help="local pretrained checkpoint to fine-tune with "
                                    "LoRA instead of training a small model from scratch (nothing is downloaded)"),
    seed: int = typer.Option(0, "--seed"),
    cap_minutes: float = typer.Option(None, "--cap-minutes",
                                      help="wall-clock safety net, minutes (default 4x the preset's budget; 0: "
                                           "none); the preset's steps define the model, and a run stopped on the "
                                           "cap is recorded as capped in run.json"),
    also: list[str] = typer.Option(None, "--also", help="another training area TWIN_DIR:DATASET_DIR (repeatable; "
                                   "map-agnostic presets): its train.jsonl joins, read with its own twin"),
    init_model: Path = typer.Option(None, "--init-model", help="adapt this trained map-agnostic model to the "
                                    "twin's area (its weights and tokenizer; use --preset adapt)"),
    as_json: bool = typer.Option(False, "--json", help="print the run record (run.json) as JSON"),
) -> None:
    """Train a route model on D/train.jsonl; writes M/ (model, tokenizer, run.json, loss.png)."""
    from ...routelm import train  # lazy: scipy.ndimage and numba at import (seconds); torch on use

    if cap_minutes is not None and cap_minutes < 0:
        raise InvalidQuery(f"--cap-minutes must be 0 (no cap) or positive, got {cap_minutes}")
    cap = "preset" if cap_minutes is None else (cap_minutes or None)
    areas = []
    for a in also or []:
        t, sep, d = a.rpartition(":")
        if not sep or not t or not d:
            raise InvalidQuery(f"--also takes TWIN_DIR:DATASET_DIR, got {a!r}")
        areas.append((Path(t), Path(d)))
    run = train(twin_dir, dataset, out, preset=preset, base_model=base_model, seed=seed, cap_minutes=cap,
                also=areas, init_model=init_model)
    if as_json:
        typer.echo(json.dumps(run, indent=1))
    else:
        typer.echo(f"trained {run['n_params']:,} parameters in {run['train_seconds']:.0f} s: loss "
                   f"{run['first_loss']:.3f} -> {run['final_loss']:.3f}; model in {out}"
                   + (f"; STOPPED ON THE SAFETY CAP at step {run.get('steps')} of {run.get('steps_planned')} "
                      "(capped: ctmap reproduce will not score it)" if run.get("capped") else ""))


def predict_cmd(
    records_file: Path = typer.Argument(..., help="dataset records to answer, e.g. D/test.jsonl"),
    model: str = typer.Option(..., "--model", help="route model directory M (or the model id with --provider openai)"),
    out: Path = typer.Option(..., "--out", help="predictions JSONL ({id, text} lines) to write"),
    decoding: str = typer.Option("constrained", "--decoding", help="free, constrained or waypoints"),
    twin_dir: Path = typer.Option(None, "--twin", help="twin directory (default: the one the model was trained on)"),
    no_system_prompt: bool = typer.Option(False, "--no-system-prompt", help="drop the system message at inference"),
    beam: int = typer.Option(4, "--beam", help="beam width of constrained decoding (1 = greedy)"),
    search: str = typer.Option("beam", "--search",
                               help="how constrained decoding chooses: beam (beam search of width --beam), astar "
                                    "(the model's most likely route, A* over waypoints; Markov-attention models; "
                                    "each prediction says which pass answered, astar_pass exact or greedy) or draws "
                                    "(no search: the cheapest of the --samples draws)"),
    samples: int = typer.Option(0, "--samples",
                                help="constrained decoding also draws N routes from the model and answers with the "
                                     "cheapest of the search's route and the draws under the query's objective"),
    temperature: float = typer.Option(1.0, "--temperature", help="temperature of the --samples draws (1: the model's own)"),
    seed: int = typer.Option(0, "--seed", help="seed of the --samples draws"),
    context: str = typer.Option("step", "--context",
                                help="what the model reads before each move: step (the query from the current "
                                     "waypoint) or route (the query and the route so far)"),
    time_limit: float = typer.Option(60.0, "--time-limit", help="cap of constrained decoding per query, seconds; "
                                                                 "a query that reaches it answers its best unfinished "
                                                                 "route (scored as a failure); 0: no cap"),
    provider: str = typer.Option("routelm", "--provider", help="routelm (local model) or openai (a tuned model id)"),
) -> None:
    """Write the model's route texts for each record; score them with `ctmap evaluate`."""
    records = read_jsonl(records_file)
    if beam < 1:
        raise InvalidQuery("--beam must be at least 1")
    if provider == "openai":
        from ...semantic.finetune import predict_openai  # lazy: ctmap.semantic pulls numba (about 1 s)

        preds = predict_openai(records, model)
    elif provider == "routelm":
        from ...routelm import predict  # lazy: scipy.ndimage and numba at import (seconds); torch on use

        preds = predict(records, Path(model), decoding, twin=twin_dir, system=not no_system_prompt, beam=beam,
                        context=context, samples=samples, temperature=temperature, seed=seed, search=search,
                        time_limit_s=time_limit or None, progress=lambda s: typer.echo(s, err=True))
    else:
        raise InvalidQuery(f"unknown provider '{provider}'; choose routelm or openai")
    write_atomic(out, "".join(json.dumps(r) + "\n" for r in preds))
    capped = sum(1 for r in preds if r.get("capped"))
    typer.echo(f"wrote {len(preds)} predictions to {out}"
               + (f"; {capped} stopped at the {time_limit:g} s cap (\"capped\": true)" if capped else ""))


def register(app: typer.Typer) -> None:
    app.command("train")(guard(train_cmd))
    app.command("predict")(guard(predict_cmd))
