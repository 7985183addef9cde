"""The start form of a simulated (population) patient asks nothing the virtual patient owns
(tracker #14): the protocol fields marked ``group: simulation`` (impairment, spasticity,
tone) are not in the form, the patient's population draw is shown instead; a patient
without a draw still sees them, folded away."""

from __future__ import annotations

from typing import Any

import pytest

from tests.conftest import Server
from tests.e2e.conftest import login, patient_tab

pytestmark = pytest.mark.e2e

SIMULATION_FIELDS = ("impairment", "spasticity", "elbow_tone_nm_per_rad")


def _csrf(page: Any) -> str:
    cookies = {c["name"]: c["value"] for c in page.context.cookies()}
    return str(cookies["rehab_csrf"])


def _open_start_form(page: Any, base_url: str, body: dict[str, Any]) -> None:
    answer = page.request.post(
        base_url + "/api/patients", data=body, headers={"X-CSRF-Token": _csrf(page)}
    )
    assert answer.status == 201, answer.text()
    patient_id = answer.json()["id"]
    page.goto(f"{base_url}/patients/{patient_id}")
    page.get_by_test_id("patient-code-heading").wait_for()
    patient_tab(page, "start")
    page.get_by_test_id("session-start").wait_for()
    page.get_by_test_id("session-kind").select_option("exo3d_fes")
    page.get_by_test_id("session-preset").wait_for()


def test_a_population_patient_is_not_asked_for_its_own_parameters(
    server: Server, browser: Any
) -> None:
    page = browser.new_page()
    page.set_default_timeout(60_000)
    login(page, server.base_url)
    _open_start_form(
        page,
        server.base_url,
        {
            "code": "E2E-POP-14",
            "affected_side": "right",
            "population_preset": "chronic_stroke",
            "population_seed": 7,
            "population_overrides": {"prognosis": "good"},
        },
    )
    for name in SIMULATION_FIELDS:
        assert page.get_by_test_id(f"protocol-{name}").count() == 0, name
    summary = page.get_by_test_id("virtual-patient")
    assert summary.is_visible()
    assert page.get_by_test_id("virtual-patient-preset").inner_text() == "chronic_stroke"
    assert page.get_by_test_id("virtual-patient-seed").inner_text() == "7"
    assert "prognosis" in page.get_by_test_id("virtual-patient-overrides").inner_text()

    # a patient without a draw keeps the fields (folded under the simulation parameters)
    _open_start_form(page, server.base_url, {"code": "E2E-LEG-14", "affected_side": "right"})
    assert page.get_by_test_id("virtual-patient").count() == 0
    for name in SIMULATION_FIELDS:
        assert page.get_by_test_id(f"protocol-{name}").count() == 1, name
    page.close()
