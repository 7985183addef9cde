"""The dashboard's typed client is generated from frontend/openapi.json: it must be
the schema the server really serves (regenerate with `make openapi`)."""

from __future__ import annotations

import json

from backend.app import create_app
from backend.launch import ROOT


def test_committed_openapi_matches_the_application() -> None:
    committed = json.loads((ROOT / "frontend" / "openapi.json").read_text())
    assert committed == create_app(start_reaper=False).openapi(), (
        "frontend/openapi.json is stale: run `make openapi` and rebuild the dashboard"
    )
