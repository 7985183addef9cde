"""FMA-UE and ARAT: totals at the extremes and in between, item errors that name the item,
the A.V and ARAT shortcut rules, and corrections as versions."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend.assessments.instruments import ARAT, FMAUE, score
from tests.backend.clinic import Clinic, arat_items, fma_items, make_clinic


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def _post(client: TestClient, clinic: Clinic, instrument: str, items: dict[str, Any]) -> Any:
    return client.post(
        f"/api/patients/{clinic.a.patient['id']}/assessments",
        json={
            "instrument": instrument,
            "assessed_on": "2026-02-01",
            "assessor": "AB",
            "phase": "interim",
            "arm": "left",
            "items": items,
        },
        headers=clinic.a.therapist,
    )


def test_catalogues_have_the_published_item_counts_and_maxima() -> None:
    assert len(FMAUE.items) == 33 and sum(max(i.allowed) for i in FMAUE.items) == 66
    assert len(ARAT.items) == 19 and sum(max(i.allowed) for i in ARAT.items) == 57
    reflex = [i for i in FMAUE.items if i.key.startswith("A.I.")]
    assert [i.allowed for i in reflex] == [(0, 2), (0, 2)]


def test_fma_totals_at_0_and_66_and_a_hand_checked_case() -> None:
    zero = score("fmaue", fma_items(0))
    full = score("fmaue", fma_items(2))
    assert not isinstance(zero, list) and zero.total == 0
    assert not isinstance(full, list) and full.total == 66
    assert full.subtotals == {"A": 36, "B": 10, "C": 14, "D": 6}
    # hand-checked: reflexes 2+2, every other A item 1 (II 9, III 3, IV 3), A.V 0 (IV not full)
    # -> A = 4 + 9 + 3 + 3 = 19; wrist all 1 -> 5; hand 2,2 + grasps 1 x5 -> 9; D 0,1,2 -> 3
    items = fma_items(1)
    items.update({"C.mass_flexion": 2, "C.mass_extension": 2})
    items.update({"D.tremor": 0, "D.dysmetria": 1, "D.time": 2})
    mid = score("fmaue", items)
    assert not isinstance(mid, list)
    assert mid.subtotals == {"A": 19, "B": 5, "C": 9, "D": 3} and mid.total == 36


def test_arat_totals_at_0_and_57_and_a_hand_checked_case() -> None:
    zero = score("arat", arat_items(0))
    full = score("arat", arat_items(3))
    assert not isinstance(zero, list) and zero.total == 0
    assert not isinstance(full, list) and full.total == 57
    assert full.subtotals == {"grasp": 18, "grip": 12, "pinch": 18, "gross": 9}
    items = arat_items(2)  # 19 x 2 = 38
    items["grasp.stone"] = 1  # -1
    items["gross.hand_to_mouth"] = 3  # +1
    mid = score("arat", items)
    assert not isinstance(mid, list) and mid.total == 38
    assert mid.subtotals == {"grasp": 11, "grip": 8, "pinch": 12, "gross": 7}


def test_arat_shortcut_fills_implied_items() -> None:
    # hardest item 3 -> subtest full; easiest item 0 -> the rest 0
    items = {
        "grasp.block_10cm": 3,
        "grip.pour_water": 1,
        "grip.tube_2_25cm": 0,
        "pinch.ball_bearing_ring_finger": 3,
        "gross.hand_behind_head": 0,
        "gross.hand_on_head": 0,
    }
    result = score("arat", items)
    assert not isinstance(result, list)
    assert result.subtotals == {"grasp": 18, "grip": 1, "pinch": 18, "gross": 0}
    assert "grasp.stone" in result.implied and "grip.washer_over_bolt" in result.implied


def test_api_computes_totals_and_ignores_nothing(app_client: TestClient, clinic: Clinic) -> None:
    r = _post(app_client, clinic, "fmaue", fma_items(2))
    assert r.status_code == 201, r.text
    assert r.json()["total"] == 66 and r.json()["max_total"] == 66
    r = _post(app_client, clinic, "arat", arat_items(0))
    assert r.status_code == 201 and r.json()["total"] == 0


@pytest.mark.parametrize(
    ("instrument", "item", "value", "allowed"),
    [
        ("fmaue", "A.I.flexors", 1, "0, 2"),
        ("fmaue", "B.circumduction", 3, "0, 1, 2"),
        ("fmaue", "D.time", -1, "0, 1, 2"),
        ("fmaue", "C.grasp_c_pincer", 10**30, "0, 1, 2"),
        ("arat", "grip.tube_1cm", 4, "0, 1, 2, 3"),
        ("arat", "pinch.marble_middle", True, "0, 1, 2, 3"),
    ],
)
def test_a_bad_item_is_a_422_naming_the_item_and_the_allowed_values(
    app_client: TestClient, clinic: Clinic, instrument: str, item: str, value: Any, allowed: str
) -> None:
    items: dict[str, Any] = fma_items(1) if instrument == "fmaue" else arat_items(2)
    items[item] = value
    r = _post(app_client, clinic, instrument, items)
    assert r.status_code == 422, r.text
    errors = r.json()["errors"]
    assert any(item in str(e["loc"]) for e in errors), errors
    if not isinstance(value, bool) and abs(value) < 100:
        assert any(allowed in e["msg"] for e in errors), errors
    listed = app_client.get(
        f"/api/patients/{clinic.a.patient['id']}/assessments", headers=clinic.a.therapist
    )
    assert listed.json()["count"] == 1  # only the fixture's baseline


def test_missing_unknown_and_av_rule_items_are_named(
    app_client: TestClient, clinic: Clinic
) -> None:
    items: dict[str, Any] = fma_items(1)
    del items["B.circumduction"]
    items["Z.bogus"] = 1
    items["A.V.normal_reflex_activity"] = 2
    r = _post(app_client, clinic, "fmaue", items)
    msgs = " ".join(e["msg"] for e in r.json()["errors"])
    assert r.status_code == 422
    assert "B.circumduction: required" in msgs and "Z.bogus" in msgs
    assert "A.V.normal_reflex_activity: scored only when A.IV is full" in msgs


def test_a_correction_makes_a_new_version_and_keeps_the_old(
    app_client: TestClient, clinic: Clinic
) -> None:
    aid = clinic.a.assessment["id"]
    t = clinic.a.therapist
    items = fma_items(1)
    items["D.time"] = 2
    body = {
        "assessed_on": "2026-01-05",
        "assessor": "TA",
        "phase": "baseline",
        "arm": "left",
        "items": items,
        "reason": "D.time was entered on the wrong line",
    }
    r = app_client.put(f"/api/assessments/{aid}", json=body, headers=t)
    assert r.status_code == 200, r.text
    assert r.json()["version"] == 2 and r.json()["total"] == clinic.a.assessment["total"] + 1
    assert (
        app_client.put(
            f"/api/assessments/{aid}", json={**body, "reason": ""}, headers=t
        ).status_code
        == 422
    )
    versions = app_client.get(f"/api/assessments/{aid}/versions", headers=t).json()
    assert versions["count"] == 2
    v1, v2 = versions["data"]
    assert v1["items"]["D.time"] == 1 and v2["items"]["D.time"] == 2
    assert v2["reason"] == body["reason"] and v2["changed_by_email"] == "therapist.a@example.org"
    assert {"field": "items.D.time", "old": 1, "new": 2} in v2["changes"]
    audit = app_client.get(
        "/api/audit",
        params={"object_type": "assessment", "object_id": str(aid), "action": "update"},
        headers=clinic.admin,
    ).json()
    assert audit["count"] == 1 and audit["data"][0]["new"]["items"]["D.time"] == 2
