"""ask(): request, route, grounded answer, warnings; the routelm provider's fallbacks; the CLI."""

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from ctmap.errors import InsideBuilding, InvalidQuery, NotUnderstood
from ctmap.interfaces.cli import app
from ctmap.semantic.ask import ask
from test_parser import landmark_twin


@pytest.fixture(scope="module")
def twin():
    return landmark_twin()


def _numbers(s):
    return [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", s)]


def test_ask_returns_request_route_answer(twin):
    res = ask(twin, "strongest signal from the station to Kiasma")
    assert set(res) == {"request", "route", "answer", "warnings"}
    assert res["request"]["objective"] == "inverse-signal"
    assert res["request"]["landmarks"] == {"start": "Central Railway Station", "end": "Kiasma"}
    direct = twin.route(res["request"]["start"], res["request"]["end"], objective="inverse-signal").to_dict()
    assert res["route"]["path"] == direct["path"] and res["route"]["cost"] == direct["cost"]
    assert set(res["route"]) == {"objective", "path", "cost", "stats", "snap", "twin_version"}
    assert res["warnings"] == []


def test_answer_is_grounded_in_the_numbers(twin):
    q = "strongest signal from (5, 60) to (110, 20)"
    res = ask(twin, q)
    st = res["route"]["stats"]
    short = twin.route((5, 60), (110, 20), objective="shortest").stats
    ans = res["answer"]
    assert f"{st['length_m']:.0f} m" in ans
    pct = 100 * (st["length_m"] - short["length_m"]) / short["length_m"]
    if abs(pct) >= 0.5 and not ans.count("also the shortest"):
        assert f"{pct:.0f}% longer than the shortest route ({short['length_m']:.0f} m)" in ans
        m = re.search(r"mean (-?\d+(?:\.\d)?) dBm vs (-?\d+(?:\.\d)?) dBm", ans)
        assert float(m.group(1)) == pytest.approx(st["mean_rss_dbm"], abs=0.5)
        assert float(m.group(2)) == pytest.approx(short["mean_rss_dbm"], abs=0.5)
    assert f"never below {st['min_rss_dbm']:.0f} dBm" in ans
    facts = (st["length_m"], short["length_m"], pct, st["mean_rss_dbm"], short["mean_rss_dbm"], st["min_rss_dbm"],
             short["min_rss_dbm"])
    allowed = set(_numbers(q)) | {round(v) for v in facts} | {round(v, 1) for v in facts}
    assert set(_numbers(ans)) <= allowed | {abs(v) for v in allowed}


def test_answer_names_the_shadow_it_avoids():
    """An open 80 m x 40 m area with a deep shadow across the straight line, a landmark in it."""
    from ctmap.twin.model import BaseStation, Landmark, Twin

    walk = np.ones((40, 80), bool)
    pg = np.full((1, 40, 80), 1e-7, np.float32)
    pg[0, 12:28, 30:50] = 1e-13  # 60 dB deeper
    t = Twin(pg, walk, [BaseStation("BS1", (40.0, 45.0, 20.0))],
             landmarks=[Landmark("Dark Alley", "street", (40.0, 20.0), (40.5, 20.5))])
    res = ask(t, "strongest signal from (5, 20) to (75, 20)")
    st = res["route"]["stats"]
    short = t.route((5, 20), (75, 20), objective="shortest").stats
    assert st["min_rss_dbm"] > short["min_rss_dbm"] + 50 and st["length_m"] > short["length_m"]
    assert "avoids the weak stretch of the shortest route near Dark Alley" in res["answer"]
    assert f"the shortest route drops to {short['min_rss_dbm']:.0f} dBm" in res["answer"]


def test_threshold_and_detour_answers(twin):
    res = ask(twin, "from (5, 60) to (110, 20) staying above -40 dBm")
    assert res["request"]["objective"] == "coverage" and res["request"]["threshold_dbm"] == -40.0
    assert f"{res['route']['stats']['outage_m']:.0f} m below -40 dBm" in res["answer"]
    res = ask(twin, "strongest signal from (5, 60) to (110, 20), no more than 5% longer")
    assert res["request"]["max_detour"] == 0.05
    short = twin.route((5, 60), (110, 20), objective="shortest").stats["length_m"]
    assert res["route"]["stats"]["length_m"] <= 1.05 * short + 1e-6
    assert "within the 5% detour limit" in res["answer"]


def test_errors(twin):
    with pytest.raises(NotUnderstood):
        ask(twin, "take me somewhere nice")
    iy, ix = np.argwhere(~twin.walkable)[0]
    with pytest.raises(InsideBuilding):
        ask(twin, f"from ({ix + 0.5}, {iy + 0.5}) to (5, 5)")
    res = ask(twin, f"from ({ix + 0.5}, {iy + 0.5}) to (5, 5)", snap=True)
    assert any("moved" in w for w in res["warnings"])
    with pytest.raises(InvalidQuery):
        ask(twin, "from (1, 1) to (5, 5)", provider="oracle")


def test_default_objective_warns(twin):
    res = ask(twin, "from (5, 60) to (110, 20)")
    assert any("default" in w for w in res["warnings"])


def test_routelm_provider_uses_valid_model_routes_and_falls_back(twin, tmp_path):
    from functools import partial

    import ctmap.routelm as routelm

    grid = twin.grid()
    good = grid.route_cells((5, 60), (110, 20), "shortest").cells
    model = lambda *a, **k: [tuple(c) for c in good]  # noqa: E731
    res = ask(twin, "strongest signal from (5.5, 60.5) to (110.5, 20.5)", provider="routelm", route_model=model)
    assert res["route"]["path"] == ((good + 0.5)).tolist() and "route model" in res["answer"]
    # an invalid model route (a jump) falls back to the planner with a note
    jump = lambda *a, **k: [(5, 60), (110, 20)]  # noqa: E731
    res = ask(twin, "strongest signal from (5.5, 60.5) to (110.5, 20.5)", provider="routelm", route_model=jump)
    assert any("invalid (jump)" in w for w in res["warnings"])
    planned = twin.route((5.5, 60.5), (110.5, 20.5), objective="inverse-signal").to_dict()
    assert res["route"]["path"] == planned["path"]
    # a model directory that is not a model: the planner answers
    not_a_model = partial(routelm.generate_route, tmp_path)
    res = ask(twin, "strongest signal from (5.5, 60.5) to (110.5, 20.5)", provider="routelm", route_model=not_a_model)
    assert res["route"]["path"] == planned["path"] and any("planner answered" in w for w in res["warnings"])
    res = ask(twin, "shortest route from (5.5, 60.5) to (110.5, 20.5)", provider="routelm", route_model=not_a_model)
    assert any("strongest-signal queries only" in w for w in res["warnings"])
    # no route model handed in: the planner answers, with a warning
    res = ask(twin, "strongest signal from (5.5, 60.5) to (110.5, 20.5)", provider="routelm")
    assert res["route"]["path"] == planned["path"]
    assert any("no route model given (model_dir)" in w for w in res["warnings"])


def test_ctmap_ask_reaches_the_route_model_of_model_dir(twin, monkeypatch, tmp_path):
    """``ctmap.ask`` (the documented entry) composes ``ctmap.routelm.generate_route`` into ``ask``."""
    import ctmap
    import ctmap.routelm as routelm

    good = twin.grid().route_cells((5, 60), (110, 20), "shortest").cells
    calls = []

    def generate_route(model_dir, tw, s, d, decoding="constrained"):
        calls.append((model_dir, tw, s, d, decoding))
        return [tuple(c) for c in good]

    monkeypatch.setattr(routelm, "generate_route", generate_route)
    q = "strongest signal from (5.5, 60.5) to (110.5, 20.5)"
    res = ctmap.ask(twin, q, provider="routelm", model_dir=tmp_path, decoding="free")
    assert calls == [(tmp_path, twin, (5, 60), (110, 20), "free")]
    assert res["route"]["path"] == ((good + 0.5)).tolist() and "route model" in res["answer"]
    res = ctmap.ask(twin, q, provider="routelm")  # no model_dir: the planner answers, as before
    assert len(calls) == 1 and any("no route model given (model_dir)" in w for w in res["warnings"])
    assert ctmap.ask(twin, q)["route"]["path"] == ask(twin, q)["route"]["path"]


@pytest.fixture(scope="module")
def twin_dir(twin, tmp_path_factory):
    return twin.save(tmp_path_factory.mktemp("tw") / "twin")


runner = CliRunner()


def test_cli_ask(twin_dir):
    r = runner.invoke(app, ["ask", str(twin_dir), "strongest signal from the station to Kiasma", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert set(doc) >= {"request", "route", "answer"} and doc["request"]["landmarks"]["end"] == "Kiasma"
    r = runner.invoke(app, ["ask", str(twin_dir), "from the moon to (1, 1)"])
    assert r.exit_code == 2 and r.stderr.startswith("NotUnderstood: ") and "Traceback" not in r.output
    r = runner.invoke(app, ["ask", str(twin_dir), "from (5, 60) to (110, 20)"])
    assert r.exit_code == 0 and r.stdout.startswith("From (5, 60) to (110, 20): ")


def test_cli_dataset_and_evaluate(twin_dir, tmp_path):
    d = tmp_path / "D"
    r = runner.invoke(app, ["dataset", str(twin_dir), "--pairs", "50", "--seed", "0", "--out", str(d), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["pairs"] == 50 and (d / "train.jsonl").exists()
    preds = tmp_path / "P.jsonl"
    recs = [json.loads(line) for line in (d / "test.jsonl").read_text().splitlines()]
    preds.write_text("".join(json.dumps({"id": x["id"], "text": x["messages"][-1]["content"]}) + "\n" for x in recs))
    md = tmp_path / "table.md"
    r = runner.invoke(app, ["evaluate", str(twin_dir), str(d / "test.jsonl"), "--predictions", f"echo={preds}",
                            "--builtin", "--json", "--markdown", str(md), "--details", str(tmp_path / "q.jsonl")])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    rows = {x["model"]: x for x in doc["rows"]}
    assert set(rows) == {"oracle", "shortest", "paper", "greedy", "echo"}
    assert set(rows["echo"]) >= {"model", "success", "coverage", "optimality", "edit_distance", "frechet_m", "n"}
    assert (rows["echo"]["success"], rows["echo"]["coverage"], rows["echo"]["optimality"],
            rows["echo"]["edit_distance"]) == (100.0, 100.0, 100.0, 0.0)
    assert "| echo | 100.0 | 100.0 | 100.0 | 0.000 |" in md.read_text()
    per_query = [json.loads(x) for x in (tmp_path / "q.jsonl").read_text().splitlines()]
    assert len(per_query) == 5 * len(recs) and all(q["valid"] for q in per_query if q["model"] == "echo")
    r = runner.invoke(app, ["evaluate", str(twin_dir), str(d / "test.jsonl")])  # built-in rows by default
    assert r.exit_code == 0 and "| oracle |" in r.stdout
    (tmp_path / "bad.jsonl").write_text("{not json\n")
    r = runner.invoke(app, ["evaluate", str(twin_dir), str(d / "test.jsonl"), "--predictions", str(tmp_path / "bad.jsonl")])
    assert r.exit_code == 2 and r.stderr.startswith("InvalidInput: ")
    r = runner.invoke(app, ["dataset", str(twin_dir), "--pairs", "10", "--out", str(tmp_path / "E"), "--variant", "x"])
    assert r.exit_code == 2 and "variant" in r.stderr and not (tmp_path / "E").exists()


def test_cli_finetune_and_predict(twin_dir, tmp_path):
    from fake_openai import FakeOpenAI

    d = tmp_path / "D"
    assert runner.invoke(app, ["dataset", str(twin_dir), "--pairs", "20", "--out", str(d), "--split", "pair",
                                "--val-fraction", "0"]).exit_code == 0
    with FakeOpenAI() as srv:
        srv.chat = lambda body: "Route (x, y): (1, 1)"
        r = runner.invoke(app, ["finetune", str(d), "--base-url", srv.base_url, "--poll", "0.01"],
                          env={"CTMAP_LLM_API_KEY": "k"})
        assert r.exit_code == 0, r.output
        model = r.stdout.strip()
        assert model.startswith("ft:gpt-4o-mini-2024-07-18")
        out = tmp_path / "P.jsonl"
        r = runner.invoke(app, ["predict-openai", str(d / "test.jsonl"), "--model", model, "--out", str(out),
                                "--base-url", srv.base_url], env={"CTMAP_LLM_API_KEY": "k"})
        assert r.exit_code == 0, r.output
        assert len(out.read_text().splitlines()) == 4
    r = runner.invoke(app, ["finetune", str(d), "--provider", "anthropic"])
    assert r.exit_code == 2


def test_landmark_in_an_enclosed_courtyard_is_moved_to_the_street():
    from ctmap.twin.model import BaseStation, Landmark, Twin

    walk = np.ones((40, 60), bool)
    walk[10:30, 20:40] = False  # a building ...
    walk[15:25, 25:35] = True  # ... with a closed courtyard
    pg = np.full((1, 40, 60), 1e-8, np.float32)
    t = Twin(pg, walk, [BaseStation("BS1", (5.0, 5.0, 20.0))],
             landmarks=[Landmark("Courtyard House", "building", (30.0, 20.0), (30.5, 20.5)),
                        Landmark("Kiosk", "kiosk", (5.0, 20.0), (5.5, 20.5))])
    res = ask(t, "from the kiosk to courtyard house")
    assert any("enclosed area" in w and "Courtyard House" in w for w in res["warnings"])
    end = res["request"]["end"]
    assert t.walkable[int(end[1]), int(end[0])] and not (25 <= end[0] < 35 and 15 <= end[1] < 25)
    assert res["route"]["path"][-1] == end
    with pytest.raises(Exception) as e:  # typed coordinates inside the courtyard are not moved
        ask(t, "from (5, 20) to (30, 20)")
    assert e.value.code == "NoRoute"


def test_ask_on_the_small_ray_traced_twin(small_twin):
    """Real Helsinki landmark names on the ray-traced twin: understood, routed, answered."""
    from ctmap.semantic.parser import match_landmark

    names = [lm.name for lm in small_twin.landmarks if match_landmark(lm.name, small_twin.landmarks) is lm]
    assert len(names) >= 2
    a, b = names[0], names[-1]
    res = ask(small_twin, f"strongest signal from {a} to {b}")
    assert res["request"]["landmarks"] == {"start": a, "end": b}
    assert res["route"]["twin_version"] == small_twin.version
    assert res["answer"].startswith(f"From {a} to {b}: ")
