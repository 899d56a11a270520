"""``ctmap ask``, ``ctmap dataset``, ``ctmap evaluate``, ``ctmap finetune``, ``ctmap predict-openai``."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ...errors import InvalidInput, InvalidQuery
from ...fileio import read_jsonl, write_atomic
from ...twin.model import Twin
from .common import echo_json, guard


def ask_cmd(
    twin_dir: Path = typer.Argument(..., help="twin directory"),
    text: str = typer.Argument(..., help="the question, e.g. \"strongest-signal path from (40, 60) to (620, 410)\""),
    provider: str = typer.Option("parser", "--provider", help="parser (offline), openai (any OpenAI-compatible "
                                 "endpoint; falls back to the parser) or routelm (the route model)"),
    as_json: bool = typer.Option(False, "--json", help="print {request, route, answer, warnings} as JSON"),
    snap: bool = typer.Option(False, "--snap", help="move points inside buildings to the nearest walkable cell"),
    model_dir: Path = typer.Option(None, "--model-dir", help="route model directory (provider routelm)"),
    decoding: str = typer.Option("constrained", "--decoding", help="route model decoding (provider routelm)"),
    llm_config: Path = typer.Option(None, "--llm-config", help="TOML file with [llm] base_url, api_key, model"),
    base_url: str = typer.Option(None, "--base-url", help="LLM endpoint, e.g. http://localhost:11434/v1"),
    llm_model: str = typer.Option(None, "--llm-model", help="LLM model name"),
    phrase: bool = typer.Option(False, "--phrase", help="let the LLM phrase the answer (numbers checked)"),
) -> None:
    """Answer a route question in words: the route and a short explanation grounded in its numbers."""
    from ...semantic.ask import ask  # lazy: ctmap.semantic pulls numba (about 1 s)
    from ...semantic.llm import load_config  # lazy: ctmap.semantic pulls numba (about 1 s)

    twin = Twin.load(twin_dir)
    llm = None
    if provider == "openai":
        llm = load_config(llm_config, base_url=base_url, model=llm_model)
    route_model = None
    if provider == "routelm" and model_dir is not None:  # the route model is handed to ask (ctmap.ask's composition)
        from ...routelm import route_model as model_of  # lazy: numba at import, PyTorch on use

        route_model = model_of(model_dir, decoding)
    res = ask(twin, text, provider=provider, snap=snap, llm=llm, model_dir=model_dir, decoding=decoding, phrase=phrase,
              route_model=route_model)
    if as_json:
        echo_json(res)
        return
    for w in res["warnings"]:
        typer.echo(f"note: {w}", err=True)
    typer.echo(res["answer"])


def dataset_cmd(
    twin_dir: Path = typer.Argument(..., help="twin directory"),
    pairs: int = typer.Option(1000, "--pairs", help="number of source-destination pairs"),
    seed: int = typer.Option(0, "--seed", help="random seed (pairs and split)"),
    out: Path = typer.Option(..., "--out", help="output directory (train.jsonl, test.jsonl, metadata.json)"),
    objective: str = typer.Option("inverse-signal", "--objective", help="objective of the target routes"),
    waypoint_spacing: float = typer.Option(10.0, "--waypoint-spacing", help="longest waypoint segment, metres "
                                           "(lossless simplification; <= cell size keeps every cell)"),
    variant: str = typer.Option("full", "--variant", help="full, no_system, no_rss or shortest_targets (ablations)"),
    split: str = typer.Option("source", "--split", help="source (default: whole sources, >= --min-separation apart, "
                                                        "to one side), region (a held-out box holds every test pair) "
                                                        "or pair (the paper's shuffle)"),
    val_fraction: float = typer.Option(0.1, "--val-fraction", help="share of pairs in val.jsonl, carved from the "
                                                                   "training side by the same rule (for tuning)"),
    min_separation: float = typer.Option(20.0, "--min-separation", help="source split: least distance, metres, "
                                                                        "between a test and a training source"),
    region: str = typer.Option(None, "--region", help="region split: the held-out box x0,y0,x1,y1 in metres "
                                                      "(default: the map's north-east quadrant)"),
    workers: int = typer.Option(None, "--workers", help="route on a local Dask cluster of N worker processes "
                                                        "(default: in this process)"),
    scheduler: str = typer.Option(None, "--scheduler", help="route on an existing Dask scheduler, tcp://HOST:PORT"),
    as_json: bool = typer.Option(False, "--json", help="print the metadata summary as JSON"),
) -> None:
    """Build the paper's fine-tuning dataset (chat records; train / val / test by --split)."""
    from ...semantic.dataset import build_dataset  # lazy: ctmap.semantic pulls numba (about 1 s)

    twin = Twin.load(twin_dir)
    meta = build_dataset(twin, pairs=pairs, seed=seed, out=out, objective=objective,
                         waypoint_spacing=waypoint_spacing, variant=variant, split=split, val_fraction=val_fraction,
                         min_separation_m=min_separation, region=_box(region), workers=workers, scheduler=scheduler,
                         progress=lambda m: typer.echo(m, err=True))
    summary = {k: v for k, v in meta.items() if k != "records"}
    if as_json:
        echo_json(summary)
        return
    t = meta["timings_s"]
    typer.echo(f"{meta['pairs']} pairs ({meta['train']} train / {meta['val']} val / {meta['test']} test, "
               f"{meta['split']['rule']} split) -> {out}; "
               f"mean {meta['mean_length_m']:.0f} m, {meta['mean_waypoints']:.1f} waypoints per route; "
               f"{t['total']:.1f} s (routing {t['route']:.1f} s)")


def _box(text: str | None):
    if text is None:
        return None
    try:
        box = [float(v) for v in text.split(",")]
    except ValueError:
        box = []
    if len(box) != 4:
        raise InvalidInput(f"--region '{text}' must be four numbers x0,y0,x1,y1 in metres")
    return box


def _load_predictions(specs: list[str]) -> dict:
    out = {}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep:
            name, path = Path(spec).stem, spec
        if name in out:
            raise InvalidInput(f"two prediction files are both named '{name}'; use NAME=PATH")
        out[name] = read_jsonl(path)
    return out


def evaluate_cmd(
    twin_dir: Path = typer.Argument(..., help="twin directory the dataset was built on"),
    test: Path = typer.Argument(..., help="test records (D/test.jsonl)"),
    predictions: list[str] = typer.Option(None, "--predictions", help="predictions JSONL ({id, text} lines); "
                                          "repeatable, NAME=PATH to name the row"),
    builtin: bool = typer.Option(False, "--builtin", help="add the oracle, shortest, paper and greedy rows "
                                 "(the default when no predictions are given)"),
    as_json: bool = typer.Option(False, "--json", help="print {rows, failures} as JSON"),
    markdown: Path = typer.Option(None, "--markdown", help="also write the table as Markdown to this file"),
    details: Path = typer.Option(None, "--details", help="also write one JSON line per model and query "
                                 "(valid, reason, J, J*, ratio, edit distance, Fréchet) to this file"),
) -> None:
    """Score route models on a test split (the paper's Table I): success, coverage, optimality, edit, Fréchet."""
    from ...semantic.evaluate import BUILTINS, evaluate, markdown_table  # lazy: numba, about 1 s at import

    twin = Twin.load(twin_dir)
    records = read_jsonl(test)
    preds = _load_predictions(predictions or [])
    res = evaluate(twin, records, preds or None, builtin=BUILTINS if (builtin or not preds) else (),
                   details=details is not None)
    table = markdown_table(res)
    if markdown is not None:
        write_atomic(markdown, table)
    if details is not None:
        write_atomic(details, "".join(json.dumps(q) + "\n" for q in res["queries"]))
    if as_json:
        echo_json({"rows": res["rows"], "failures": res["failures"], "warnings": res["warnings"]})
        return
    for w in res["warnings"][:10]:
        typer.echo(f"note: {w}", err=True)
    typer.echo(table, nl=False)


def finetune_cmd(
    dataset_dir: Path = typer.Argument(..., help="dataset directory (with train.jsonl)"),
    provider: str = typer.Option("openai", "--provider", help="fine-tuning service (openai)"),
    model: str = typer.Option("gpt-4o-mini-2024-07-18", "--model", help="base model"),
    epochs: int = typer.Option(3, "--epochs"),
    batch_size: int = typer.Option(10, "--batch-size"),
    poll_s: float = typer.Option(10.0, "--poll", help="seconds between status checks"),
    llm_config: Path = typer.Option(None, "--llm-config", help="TOML file with [llm] base_url, api_key"),
    base_url: str = typer.Option(None, "--base-url", help="endpoint (default: OpenAI)"),
) -> None:
    """Fine-tune a chat model on D/train.jsonl (OpenAI protocol); records the model id in D/finetune.json."""
    from ...semantic.finetune import finetune_openai  # lazy: ctmap.semantic pulls numba (about 1 s)
    from ...semantic.llm import load_config  # lazy: ctmap.semantic pulls numba (about 1 s)

    if provider != "openai":
        raise InvalidQuery(f"unknown fine-tuning provider '{provider}' (only 'openai'); for a local route model "
                           "use 'ctmap train'")
    cfg = load_config(llm_config, base_url=base_url, model=model)
    rec = finetune_openai(dataset_dir, model=model, config=cfg, n_epochs=epochs, batch_size=batch_size,
                          poll_s=poll_s, on_event=lambda m: typer.echo(m, err=True))
    typer.echo(rec["fine_tuned_model"])


def predict_openai_cmd(
    test: Path = typer.Argument(..., help="test records (D/test.jsonl)"),
    model: str = typer.Option(..., "--model", help="model id (e.g. the fine_tuned_model of D/finetune.json)"),
    out: Path = typer.Option(..., "--out", help="predictions JSONL to write"),
    llm_config: Path = typer.Option(None, "--llm-config", help="TOML file with [llm] base_url, api_key"),
    base_url: str = typer.Option(None, "--base-url", help="endpoint (default: OpenAI)"),
) -> None:
    """Predict routes for test records with an OpenAI-protocol chat model; the output feeds 'ctmap evaluate'."""
    from ...semantic.finetune import predict_openai  # lazy: ctmap.semantic pulls numba (about 1 s)
    from ...semantic.llm import load_config  # lazy: ctmap.semantic pulls numba (about 1 s)

    records = read_jsonl(test)
    preds = predict_openai(records, model, config=load_config(llm_config, base_url=base_url, model=model))
    write_atomic(out, "".join(json.dumps(p) + "\n" for p in preds))
    failed = sum(1 for p in preds if p.get("error"))
    typer.echo(f"{len(preds)} predictions -> {out}" + (f" ({failed} requests failed)" if failed else ""))


def register(app: typer.Typer) -> None:
    app.command("ask")(guard(ask_cmd))
    app.command("dataset")(guard(dataset_cmd))
    app.command("evaluate")(guard(evaluate_cmd))
    app.command("finetune")(guard(finetune_cmd))
    app.command("predict-openai")(guard(predict_openai_cmd))
