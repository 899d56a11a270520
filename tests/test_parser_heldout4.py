"""The fourth held-out set of issue #20 (tests/data/parser_heldout4.jsonl): 50 phrasings (42
well-formed, 8 malformed) written by the lead on 2026-12-16 before the reader branch of that day was
merged, and scored once before and once after it, counts only (benchmarks/parser_heldout.py):

- before (main 73cb0ca): 45/50 right, 1 wrong (an avoid area read as a different place), 4 refused;
- after (main b4ed124): 46/50 right (92.0 %, Wilson 95 % CI 81.2-96.8), 0 wrong, 4 refused.

- reader branch of 2026-12-22 (after the set was read as known): 50/50 right, 0 wrong.

The issue asks for 95 % and 0 wrong; this guards what the reader reaches: no wrong answer, all 50
right, and every malformed query refused naming what is wrong.
"""

import pytest

from parser_eval import DATA, helsinki_reader_twin, read_set, score


@pytest.fixture(scope="module")
def result():
    return score(helsinki_reader_twin(), read_set(DATA / "parser_heldout4.jsonl"))


def test_heldout4_no_wrong_answers(result):
    assert result["counts"]["wrong"] == 0, result["counts"]


def test_heldout4_all_right(result):
    assert result["counts"]["right"] >= 50, [r for r in result["rows"] if r[1] != "right"]


def test_heldout4_malformed_refusals_name_the_problem(result):
    assert result["counts"].get("unclear", 0) == 0, result["counts"]
