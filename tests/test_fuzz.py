"""Fuzzing the REST API from its own OpenAPI schema (schemathesis, small size): whatever a client sends,
the server answers without a 5xx, in the error shape {code, message}, with the status codes and
content types the schema declares.

The app is built at collection time (schemathesis' lazy ``from_fixture`` does not work with this
pytest); it serves a synthetic twin, so building it takes well under a second.
"""

from __future__ import annotations

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402

from ctmap.interfaces import api as api_mod  # noqa: E402
from ctmap.twin.synthetic import synthetic_twin  # noqa: E402

EXAMPLES = 20  # per operation and generation mode: small, so the suite stays fast

TOKEN = "fuzz-token-0123456789abcdef"  # writes need a bearer token; schemathesis also tries them without
AUTH = {"Authorization": f"Bearer {TOKEN}"}
schema = schemathesis.openapi.from_asgi(
    "/openapi.json", api_mod.create_app(twin=synthetic_twin(nx=80, ny=60), tokens=[TOKEN]))


@schema.parametrize()
@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_no_server_errors(case):
    resp = case.call(headers=AUTH)
    assert resp.status_code < 500, f"{case.method} {case.path} -> {resp.status_code}: {resp.text[:300]}"
    if resp.status_code >= 400:
        body = resp.json()
        assert set(body) >= {"code", "message"} and body["message"], body
    case.validate_response(resp, excluded_checks=_excluded(), headers=AUTH)


def _excluded():
    """Checks that do not apply: a request valid by the schema may still be refused by design (a point
    off the map is OutOfBounds, one in a building InsideBuilding, two points apart NoRoute)."""
    from schemathesis.specs.openapi import checks

    return [checks.positive_data_acceptance]
