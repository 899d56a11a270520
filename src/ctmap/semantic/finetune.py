"""OpenAI fine-tuning of a chat model on the CTMap dataset, and predictions from the tuned model.

``finetune_openai(D)`` uploads ``D/train.jsonl`` (purpose ``fine-tune``; only each record's
``messages``, the service's format), creates a supervised job
(the paper: ``gpt-4o-mini-2024-07-18``, 3 epochs, batch size 10), follows it until it ends, and
records the job and the resulting model id in ``D/finetune.json`` (written atomically).
``predict_openai(records, model)`` asks the tuned model each test query and returns ``{"id",
"text"}`` lines for the evaluation harness. Both work with any endpoint speaking OpenAI's protocol.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..errors import InvalidInput, ProviderError
from ..fileio import read_jsonl, write_atomic
from .llm import LLMConfig, load_config, make_client

PAPER_MODEL = "gpt-4o-mini-2024-07-18"
TERMINAL = ("succeeded", "failed", "cancelled")


def _openai_call(what: str, fn, *a, **kw):
    import openai  # lazy: openai pulls httpx and pydantic (slow to import)

    try:
        return fn(*a, **kw)
    except openai.OpenAIError as e:
        raise ProviderError(f"{what} failed: {type(e).__name__}: {e}") from None


def finetune_openai(dataset_dir, *, model: str = PAPER_MODEL, config: LLMConfig | None = None, n_epochs: int = 3,
                    batch_size: int = 10, seed: int = 0, poll_s: float = 10.0, max_wait_s: float | None = None,
                    on_event=None, client=None) -> dict:
    """Fine-tune ``model`` on ``dataset_dir/train.jsonl``; return (and record) the job summary.

    ``on_event(message)`` is called with each new job event while following. Raises ProviderError
    when the service fails or the job ends other than ``succeeded`` (the record is written anyway).
    """
    d = Path(dataset_dir)
    train = d / "train.jsonl"
    if not train.is_file():
        raise InvalidInput(f"'{train}' does not exist; build the dataset with 'ctmap dataset TWIN --out {d}'")
    records = read_jsonl(train)
    if not records:
        raise InvalidInput(f"'{train}' has no records")
    if any(not isinstance(r.get("messages"), list) for r in records):
        raise InvalidInput(f"'{train}' has records without 'messages'; is it a CTMap dataset?")
    # the service's format is {"messages": [...]} per line: leave out our id and meta
    payload = "".join(json.dumps({"messages": r["messages"]}) + "\n" for r in records).encode()
    cfg = config or load_config(model=model)
    if not cfg.model:
        cfg.model = model
    client = client or make_client(cfg)
    up = _openai_call("uploading the training file", client.files.create, file=(train.name, payload),
                      purpose="fine-tune")
    hyper = {"n_epochs": int(n_epochs), "batch_size": int(batch_size)}
    job = _openai_call("creating the fine-tuning job", client.fine_tuning.jobs.create, model=model,
                       training_file=up.id, seed=seed,
                       method={"type": "supervised", "supervised": {"hyperparameters": hyper}})
    seen: set = set()
    t0 = time.monotonic()
    events: list[str] = []
    while True:
        job = _openai_call("reading the job", client.fine_tuning.jobs.retrieve, job.id)
        page = _openai_call("reading the job events", client.fine_tuning.jobs.list_events, job.id, limit=50)
        for ev in sorted(page.data, key=lambda e: e.created_at):
            if ev.id not in seen:
                seen.add(ev.id)
                events.append(ev.message)
                if on_event is not None:
                    on_event(f"[{job.status}] {ev.message}")
        if job.status in TERMINAL:
            break
        if max_wait_s is not None and time.monotonic() - t0 > max_wait_s:
            break
        time.sleep(poll_s)
    record = {
        "provider": "openai", "base_url": cfg.base_url, "base_model": model, "job_id": job.id,
        "training_file": up.id, "status": job.status, "fine_tuned_model": job.fine_tuned_model,
        "hyperparameters": hyper, "seed": seed, "trained_tokens": job.trained_tokens,
        "error": job.error.message if job.error else None, "events": events, "recorded_at": int(time.time()),
    }
    write_atomic(d / "finetune.json", json.dumps(record, indent=1))
    if job.status not in TERMINAL:
        raise ProviderError(f"job {job.id} still {job.status} after {max_wait_s} s; its state is in {d / 'finetune.json'}")
    if job.status != "succeeded":
        raise ProviderError(f"fine-tuning job {job.id} {job.status}: {record['error'] or 'no reason given'}")
    return record


def predict_openai(records: list[dict], model: str, *, config: LLMConfig | None = None, client=None,
                   temperature: float = 0.0, max_tokens: int | None = None) -> list[dict]:
    """Ask ``model`` each record's question (its system and user messages); ``[{"id", "text"}]``.

    A request that fails is recorded with an empty text (the harness counts it unparseable) and the
    error in ``"error"``, so one network hiccup does not lose a whole run.
    """
    import openai  # lazy: openai pulls httpx and pydantic (slow to import)

    cfg = config or load_config(model=model)
    cfg.model = model
    client = client or make_client(cfg)
    out = []
    for rec in records:
        msgs = [m for m in rec.get("messages", []) if m.get("role") in ("system", "user")]
        if not msgs:
            raise InvalidInput(f"record {rec.get('id')!r} has no user message")
        kw = {"max_tokens": max_tokens} if max_tokens else {}
        try:
            resp = client.chat.completions.create(model=model, messages=msgs, temperature=temperature, **kw)
            out.append({"id": rec.get("id"), "text": resp.choices[0].message.content or ""})
        except (openai.OpenAIError, AttributeError, IndexError) as e:
            out.append({"id": rec.get("id"), "text": "", "error": f"{type(e).__name__}: {e}"})
    return out
