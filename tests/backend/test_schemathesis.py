"""Schemathesis over the whole OpenAPI schema, in-process against the ASGI app on SQLite:
no server error, every status is one the operation documents, every documented response
matches its schema, and every 4xx body is an RFC 9457 problem document."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.backend.clinic import make_clinic

schemathesis = pytest.importorskip("schemathesis")
hypothesis = pytest.importorskip("hypothesis")

MAX_EXAMPLES = 10  # per operation: the whole run stays around a minute on 2 shared cores
SKIP = {
    ("POST", "/api/auth/logout"),  # would revoke the token the run uses
    # readiness: no worker runs here, so its 503 is its right answer (tests/backend/test_guard)
    ("GET", "/api/ready"),
}


@pytest.fixture
def database_url(tmp_path) -> str:  # type: ignore[no-untyped-def]
    """SQLite only: the schema is the same on both databases, the run is long enough."""
    return f"sqlite:///{tmp_path / 'rehab.db'}"


def problem_document(ctx: object, response: Any, case: object) -> bool | None:
    """A 4xx answer is an RFC 9457 problem document (422: with ``errors``), whatever the
    operation documents."""
    import jsonschema_rs  # schemathesis's own validator

    from backend.errors import PROBLEM_MEDIA_TYPE, document_problems

    if not 400 <= response.status_code < 500:
        return None
    media = response.headers.get("content-type", [""])
    media = media[0] if isinstance(media, list) else media
    assert media.startswith(PROBLEM_MEDIA_TYPE), f"{response.status_code} answered as {media}"
    components = document_problems({"paths": {}})["components"]["schemas"]
    name = "ValidationProblem" if response.status_code == 422 else "Problem"
    body = response.json()
    jsonschema_rs.validate({**components[name], "components": {"schemas": components}}, body)
    assert body["status"] == response.status_code, body
    return True


def test_schemathesis_finds_no_server_error_and_no_schema_mismatch(
    app_client: TestClient,
) -> None:
    from hypothesis import HealthCheck, Phase, given, settings
    from schemathesis.checks import not_a_server_error
    from schemathesis.specs.openapi.checks import (
        content_type_conformance,
        response_schema_conformance,
        status_code_conformance,
    )

    clinic = make_clinic(app_client)
    schema = schemathesis.openapi.from_asgi("/api/openapi.json", app_client.app)
    checks = [
        not_a_server_error,
        status_code_conformance,
        response_schema_conformance,
        content_type_conformance,
        problem_document,
    ]
    operations = 0
    cases = 0
    failures: list[str] = []
    for result in schema.get_all_operations():
        operation = result.ok()
        if (operation.method.upper(), operation.path) in SKIP:
            continue
        operations += 1

        @settings(
            max_examples=MAX_EXAMPLES,
            deadline=None,
            database=None,
            derandomize=True,
            phases=[Phase.explicit, Phase.generate],
            suppress_health_check=list(HealthCheck),
        )
        @given(case=operation.as_strategy())
        def run(case: object) -> None:
            nonlocal cases
            cases += 1
            case.call_and_validate(headers=clinic.admin, checks=checks)  # type: ignore[attr-defined]

        try:
            run()
        except Exception as exc:  # collect every failing operation, then report them all
            failures.append(f"{operation.method.upper()} {operation.path}: {exc}"[:2000])
    print(f"schemathesis: {operations} operations, {cases} cases")
    assert operations >= 20
    assert not failures, "\n\n".join(failures)
