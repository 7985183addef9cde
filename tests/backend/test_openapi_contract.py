"""The OpenAPI a client generator reads: stable operation ids, security on every
operation that needs a login, every error status documented as a problem document,
examples on the main request bodies."""

from __future__ import annotations

import json
import re
from typing import Any

import pytest

from backend.app import create_app

#: answer without a login
PUBLIC = {("GET", "/api/health"), ("GET", "/api/ready"), ("POST", "/api/auth/login")}
METHODS = ("get", "put", "post", "delete", "patch", "head", "options")
#: FastAPI's generated ids end in the path and the method (list_patients_api_patients_get)
GENERATED = re.compile(r"_(get|put|post|delete|patch|head|options)$|_api_")
CAMEL = re.compile(r"^[a-z][a-zA-Z0-9]*$")


@pytest.fixture(scope="module")
def schema() -> dict[str, Any]:
    return create_app(start_reaper=False).openapi()


def _operations(schema: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    return [
        (method.upper(), path, op)
        for path, item in schema["paths"].items()
        for method, op in item.items()
        if method in METHODS
    ]


def test_operation_ids_are_stable_names_not_generated(schema: dict[str, Any]) -> None:
    ops = _operations(schema)
    assert len(ops) >= 40
    ids = [op["operationId"] for _, _, op in ops]
    assert len(ids) == len(set(ids)), "duplicate operation ids"
    for method, path, op in ops:
        oid = op["operationId"]
        assert CAMEL.match(oid) and not GENERATED.search(oid), (method, path, oid)
        assert op.get("tags"), (method, path)
    by_path = {(m, p): op["operationId"] for m, p, op in ops}
    assert by_path[("GET", "/api/patients")] == "listPatients"
    assert by_path[("GET", "/api/patients/{patient_id}/fhir")] == "patientFhir"
    assert by_path[("POST", "/api/sessions/{session_id}/control")] == "controlSession"


def test_every_non_public_operation_declares_security(schema: dict[str, Any]) -> None:
    schemes = schema["components"].get("securitySchemes", {})
    assert schemes, "no security schemes declared"
    assert any(s.get("type") == "http" and s.get("scheme") == "bearer" for s in schemes.values())
    assert any(s.get("type") == "apiKey" and s.get("in") == "cookie" for s in schemes.values())
    for method, path, op in _operations(schema):
        if (method, path) in PUBLIC:
            continue
        security = op.get("security")
        assert security, f"{method} {path} declares no security"
        for requirement in security:
            assert set(requirement) <= set(schemes), (method, path, requirement)


def test_every_error_status_is_documented_as_a_problem_document(schema: dict[str, Any]) -> None:
    problem = {"$ref": "#/components/schemas/Problem"}
    validation = {"$ref": "#/components/schemas/ValidationProblem"}
    for method, path, op in _operations(schema):
        responses = op["responses"]
        for code, response in responses.items():
            if code[0] in "45":
                content = response["content"]
                assert list(content) == ["application/problem+json"], (method, path, code)
                expected = validation if code == "422" else problem
                assert content["application/problem+json"]["schema"] == expected
        if (method, path) in PUBLIC:
            continue
        # a login can be refused (403: role, site, CSRF); a display token only fails (401)
        token_only = op.get("security") == [{"displayToken": []}]
        needed = {"401", "503"} if token_only else {"401", "403", "503"}
        assert needed <= set(responses), (method, path, sorted(responses))
        if "{" in path:
            assert "404" in responses, (method, path)
        if "requestBody" in op or op.get("parameters"):
            assert "422" in responses, (method, path)
        if "requestBody" in op:  # a change, which the object's state may refuse
            assert "409" in responses, (method, path)
    login = schema["paths"]["/api/auth/login"]["post"]["responses"]
    assert {"401", "422", "429", "503"} <= set(login)
    assert "503" in schema["paths"]["/api/ready"]["get"]["responses"]
    # 304 only where an ETag is sent: the immutable reads (backend/http_cache.py)
    revalidated = {(m, p) for m, p, op in _operations(schema) if "304" in op["responses"]}
    assert revalidated and all(m == "GET" for m, _ in revalidated), revalidated
    assert ("GET", "/api/sessions/{session_id}/trials/{index}/samples") in revalidated
    assert ("GET", "/api/sessions/{session_id}") not in revalidated  # live state: never cached


def test_main_request_bodies_have_valid_examples(schema: dict[str, Any]) -> None:
    from pydantic import BaseModel

    from backend.assessments.schemas import AssessmentCreate
    from backend.auth.schemas import LoginRequest, UserCreate
    from backend.patients.schemas import PatientCreate
    from backend.sessions.schemas import ControlRequest, SessionCreate
    from backend.sites.schemas import SiteCreate

    models: list[type[BaseModel]] = [
        AssessmentCreate,
        LoginRequest,
        UserCreate,
        PatientCreate,
        ControlRequest,
        SessionCreate,
        SiteCreate,
    ]
    components = schema["components"]["schemas"]
    for model in models:
        examples = components[model.__name__].get("examples")
        assert examples, model.__name__
        for example in examples:
            model.model_validate_json(json.dumps(example))  # strict models read JSON
