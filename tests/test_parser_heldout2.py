"""The held-out set of issue #20 (tests/data/parser_heldout2.jsonl): 100 phrasings written before the
reader learnt via points, avoid areas, filler and paraphrased objectives, and never tuned on.

Scored with benchmarks/parser_heldout.py (only counts and categories read, never the cases that
failed): before the change 48/100 right, 0 wrong, 50 refused, 2 refused without naming the problem;
after it 94/100 right, 0 wrong, 6 refused (with the embedding model and without it). The issue
asked for 95; 94 is what the reader reached. The reader branch of 2026-12-22 (typo matcher, filler,
phrase families; tuned on parser_dev.jsonl and parser_dev2.jsonl, these failures read as known) reaches
100/100, so this guards 100: no wrong answer (a misread endpoint,
objective, constraint, via point or avoid area, or an answer to a malformed query), and every
malformed query refused naming what is wrong.
"""

import pytest

from parser_eval import DATA, helsinki_reader_twin, read_set, score


@pytest.fixture(scope="module")
def result():
    return score(helsinki_reader_twin(), read_set(DATA / "parser_heldout2.jsonl"))


def test_heldout_has_100_cases_with_malformed_ones(result):
    cases = read_set(DATA / "parser_heldout2.jsonl")
    assert result["n"] == 100 and sum(bool(c.get("refuse")) for c in cases) >= 10


def test_heldout_no_wrong_answers(result):
    assert result["counts"]["wrong"] == 0, [r for r in result["rows"] if r[1] == "wrong"]


def test_heldout_all_right(result):
    assert result["counts"]["right"] >= 100, [r for r in result["rows"] if r[1] != "right"]


def test_heldout_malformed_refusals_name_the_problem(result):
    assert result["counts"]["unclear"] == 0
