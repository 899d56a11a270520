"""The sixth held-out set of issue #20 (tests/data/parser_heldout6.jsonl): 100 phrasings (91
well-formed, 9 malformed) written blind to the reader on 2026-12-22, scored once on main 18c1b2c:
66/100 right, 2 wrong, 32 refused (benchmarks/parser_heldout.py).

Its failures were then read, so it is development data: its families were rephrased into
tests/data/parser_dev4.jsonl first and general rules written for them (:mod:`ctmap.semantic.roles`
and the phrase tables), after which it reads 100/100, 0 wrong. A set it has not seen is the measure
of the issue's goal; this guards what it reaches.
"""

import pytest

from parser_eval import DATA, helsinki_reader_twin, read_set, score


@pytest.fixture(scope="module")
def result():
    return score(helsinki_reader_twin(), read_set(DATA / "parser_heldout6.jsonl"))


def test_heldout6_no_wrong_answers(result):
    assert result["counts"]["wrong"] == 0, [r for r in result["rows"] if r[1] == "wrong"]


def test_heldout6_right_at_least_as_measured(result):
    assert result["counts"]["right"] >= 100, [r for r in result["rows"] if r[1] != "right"]


def test_heldout6_malformed_refusals_name_the_problem(result):
    assert result["counts"].get("unclear", 0) == 0, result["counts"]
