"""The LLM provider and OpenAI fine-tuning against a local server speaking OpenAI's protocol."""

import json

import pytest

from ctmap.errors import InvalidInput, InvalidQuery, NotUnderstood, ProviderError
from ctmap.fileio import read_jsonl
from ctmap.semantic.ask import ask
from ctmap.semantic.dataset import build_dataset
from ctmap.semantic.finetune import finetune_openai, predict_openai
from ctmap.semantic.llm import ROUTE_REQUEST_SCHEMA, LLMConfig, llm_request, load_config, request_from_tool_arguments
from fake_openai import FakeOpenAI
from test_parser import landmark_twin


@pytest.fixture(scope="module")
def twin():
    return landmark_twin()


@pytest.fixture()
def server():
    with FakeOpenAI() as srv:
        yield srv


def cfg(server):
    return LLMConfig(base_url=server.base_url, api_key="test-key", model="fake-model", timeout_s=5)


def tool(**args):
    return {"tool": "plan_route", "arguments": {"understood": True, **args}}


def test_tool_call_becomes_a_request(twin, server):
    server.chat = lambda body: tool(start={"landmark": "Kiasma"}, end={"x": 40, "y": 60}, objective="shortest")
    text = "shortest way from kiasma to (40, 60)"
    req = llm_request(text, twin, cfg(server))
    kiasma = next(lm for lm in twin.landmarks if lm.name == "Kiasma")
    assert req.start == tuple(kiasma.cell_m) and req.end == (40.0, 60.0) and req.objective == "shortest"
    assert req.landmarks == {"start": "Kiasma"}
    body = server.log[-1][2]
    assert body["tools"][0]["function"]["parameters"] == ROUTE_REQUEST_SCHEMA
    assert body["tool_choice"]["function"]["name"] == "plan_route"
    system = body["messages"][0]["content"]
    assert "Kiasma" in system and "Central Railway Station" in system and "Rautatieasema" in system
    assert body["messages"][1] == {"role": "user", "content": text}


def test_lat_lon_threshold_and_detour(twin, server):
    server.chat = lambda body: tool(start={"x": 10, "y": 12}, end={"landmark": "Old Market Hall"},
                                    threshold_dbm=-90, max_detour=0.2)
    req = llm_request("from (10, 12) to the market hall above -90 dBm, 20% longer at most", twin, cfg(server))
    assert req.objective == "coverage" and req.threshold_dbm == -90 and req.max_detour == 0.2


@pytest.mark.parametrize("args, error", [
    ({"understood": False, "missing": "no destination"}, NotUnderstood),
    ({"understood": True, "start": {"x": 10, "y": 12}, "end": {"x": 99, "y": 12}}, InvalidQuery),  # 99 invented
    ({"understood": True, "start": {"x": 10, "y": 12}, "end": {"landmark": "Louvre"}}, InvalidQuery),
    ({"understood": True, "start": {"x": 10, "y": 12}, "end": {"landmark": "Kiasma"}}, InvalidQuery),  # not named
    ({"understood": True, "start": {"x": 10, "y": 12}, "end": {"x": 12, "y": 10}, "objective": "fastest"}, InvalidQuery),
    ({"understood": True, "start": {"x": 10, "y": 12}, "end": {"x": 12, "y": 10}, "threshold_dbm": -75}, InvalidQuery),
    ({"understood": True, "start": {"x": 10}, "end": {"x": 12, "y": 10}}, InvalidQuery),
    ({"understood": True, "start": {"x": 10, "y": 12}, "end": {"x": 12, "y": 10}, "colour": "red"}, InvalidQuery),
    ("not a dict", InvalidQuery),
])
def test_llm_output_is_validated_like_user_input(twin, args, error):
    with pytest.raises(error):
        request_from_tool_arguments(args, "from (10, 12) to (12, 10) please", twin)


@pytest.mark.parametrize("reply", [
    (500, {"error": {"message": "overloaded"}}),
    "I think you should walk north.",  # no tool call
    {"tool": "plan_route", "arguments": "{not json"},
    {"tool": "other_tool", "arguments": {}},
    {"tool": "plan_route", "arguments": {"understood": True, "start": {"x": 1, "y": 2}, "end": {"x": 3, "y": 4}}},
])
def test_ask_falls_back_to_the_parser_with_a_warning(twin, server, reply):
    server.chat = lambda body: reply
    res = ask(twin, "strongest signal from (40, 60) to (62, 41)", provider="openai", llm=cfg(server))
    assert res["request"]["start"] == [40.0, 60.0] and res["request"]["end"] == [62.0, 41.0]
    assert any("offline parser" in w for w in res["warnings"])


def test_ask_with_the_llm_and_phrasing(twin, server):
    def chat(body):
        if body.get("tools"):
            return tool(start={"landmark": "Kiasma"}, end={"landmark": "Ateneum Art Museum"})
        facts = body["messages"][-1]["content"]
        return "Here you go! " + facts  # keeps every number
    server.chat = chat
    res = ask(twin, "best signal from Kiasma to the Ateneum", provider="openai", llm=cfg(server), phrase=True)
    assert res["request"]["landmarks"] == {"start": "Kiasma", "end": "Ateneum Art Museum"}
    assert res["answer"].startswith("Here you go! From Kiasma to Ateneum Art Museum")
    assert not res["warnings"]
    server.chat = lambda body: (tool(start={"landmark": "Kiasma"}, end={"landmark": "Ateneum Art Museum"})
                                if body.get("tools") else "It is 5 m long and never below -20 dBm.")
    res = ask(twin, "best signal from Kiasma to the Ateneum", provider="openai", llm=cfg(server), phrase=True)
    assert res["answer"].startswith("From Kiasma") and any("phrasing" in w for w in res["warnings"])


def test_unconfigured_or_unreachable_provider_falls_back(twin, monkeypatch):
    for k in ("CTMAP_LLM_BASE_URL", "CTMAP_LLM_API_KEY", "CTMAP_LLM_MODEL", "CTMAP_LLM_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("HOME", "/nonexistent")
    res = ask(twin, "from (40, 60) to (62, 41)", provider="openai")
    assert any("no LLM model configured" in w for w in res["warnings"])
    dead = LLMConfig(base_url="http://127.0.0.1:9/v1", api_key="k", model="m", timeout_s=2)
    res = ask(twin, "from (40, 60) to (62, 41)", provider="openai", llm=dead)
    assert any("endpoint failed" in w for w in res["warnings"])


def test_config_sources(tmp_path, monkeypatch):
    for k in ("CTMAP_LLM_BASE_URL", "CTMAP_LLM_API_KEY", "CTMAP_LLM_MODEL", "CTMAP_LLM_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    f = tmp_path / "llm.toml"
    f.write_text('[llm]\nbase_url = "http://localhost:11434/v1"\nmodel = "llama3"\ntimeout_s = 7\n')
    c = load_config(f)
    assert (c.base_url, c.model, c.timeout_s, c.api_key) == ("http://localhost:11434/v1", "llama3", 7.0, None)
    monkeypatch.setenv("CTMAP_LLM_MODEL", "qwen")
    monkeypatch.setenv("CTMAP_LLM_CONFIG", str(f))
    assert load_config().model == "qwen"
    assert load_config(model="explicit").model == "explicit"
    with pytest.raises(InvalidQuery):
        load_config(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("[llm\n")
    with pytest.raises(InvalidQuery):
        load_config(tmp_path / "bad.toml")
    with pytest.raises(ProviderError):
        LLMConfig().require()


@pytest.fixture(scope="module")
def dataset(synthetic, tmp_path_factory):
    out = tmp_path_factory.mktemp("ft") / "D"
    build_dataset(synthetic, pairs=20, seed=0, out=out, split="pair", val_fraction=0.0)
    return out


def test_finetune_uploads_creates_follows_and_records(dataset):
    with FakeOpenAI(polls_to_finish=3) as srv:
        events = []
        rec = finetune_openai(dataset, config=cfg(srv), poll_s=0.01, on_event=events.append)
        assert rec["status"] == "succeeded" and rec["fine_tuned_model"].startswith("ft:gpt-4o-mini-2024-07-18:")
        up = next(iter(srv.files.values()))
        lines = [json.loads(x) for x in up["content"].decode().splitlines()]
        assert up["purpose"] == "fine-tune" and [set(x) for x in lines] == [{"messages"}] * 16
        assert [x["messages"] for x in lines] == [r["messages"] for r in read_jsonl(dataset / "train.jsonl")]
        create = next(b for m, p, b in srv.log if p.endswith("/fine_tuning/jobs") and m == "POST")
        assert create["model"] == "gpt-4o-mini-2024-07-18" and create["training_file"] == up["id"]
        assert create["method"]["supervised"]["hyperparameters"] == {"n_epochs": 3, "batch_size": 10}
        assert any("successfully completed" in e for e in events)
        disk = json.loads((dataset / "finetune.json").read_text())
        assert disk["fine_tuned_model"] == rec["fine_tuned_model"] and disk["job_id"] == rec["job_id"]


def test_finetune_failure_is_a_provider_error(dataset, tmp_path):
    with FakeOpenAI(fail_job=True) as srv:
        with pytest.raises(ProviderError, match="failed"):
            finetune_openai(dataset, config=cfg(srv), poll_s=0.01)
        assert json.loads((dataset / "finetune.json").read_text())["status"] == "failed"
    with pytest.raises(InvalidInput):
        finetune_openai(tmp_path, config=LLMConfig(base_url="http://127.0.0.1:9/v1", model="m"))


def test_predict_openai_feeds_the_harness(synthetic, dataset):
    from ctmap.semantic.evaluate import evaluate

    recs = read_jsonl(dataset / "test.jsonl")
    answers = {r["messages"][1]["content"]: r["messages"][2]["content"] for r in recs}
    with FakeOpenAI() as srv:
        srv.chat = lambda body: answers.get(body["messages"][-1]["content"], (500, {"error": {"message": "x"}}))
        preds = predict_openai(recs, "ft:fake", config=cfg(srv))
        bodies = [b for m, p, b in srv.log if p.endswith("/chat/completions")]
        assert [m["role"] for m in bodies[0]["messages"]] == ["system", "user"] and bodies[0]["model"] == "ft:fake"
    row = evaluate(synthetic, recs, preds)["rows"][0]
    assert (row["success"], row["coverage"], row["edit_distance"]) == (100.0, 100.0, 0.0)
