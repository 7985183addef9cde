"""FHIR export: a transaction Bundle a server accepts (conditional creates on stable
identifiers), validated with fhir.resources R4B, codes and UCUM units as documented."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

fhir_resources = pytest.importorskip("fhir.resources")


@dataclass
class Records:
    sessionmaker: Any
    a1: int  # site A, SYN-001
    a2: int  # site A, SYN-002
    b1: int  # site B, SYN-001 (the same code as a1, another site)


@pytest.fixture
def records(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Iterator[Records]:
    from backend import config, db
    from backend.auth.service import default_site
    from backend.cli import migrate
    from backend.reports.synthetic import make_history
    from backend.sites.models import Site
    from tests.conftest import configure

    configure(monkeypatch, tmp_path, f"sqlite:///{tmp_path / 'rehab.db'}")
    monkeypatch.setenv("REHAB_FHIR_BASE", "https://fhir.clinic.example/rehab/")
    config.get_settings.cache_clear()
    migrate()
    with db.get_sessionmaker()() as s:
        a = default_site(db=s)
        b = Site(code="B", name="Clinic B")
        s.add(b)
        s.commit()
        a1 = make_history(s, site_id=a.id, code="SYN-001", sessions=3, trials=4).id
        a2 = make_history(s, site_id=a.id, code="SYN-002", sessions=2, trials=3).id
        b1 = make_history(s, site_id=b.id, code="SYN-001", sessions=2, trials=3).id
    yield Records(db.get_sessionmaker(), a1, a2, b1)
    db.get_engine().dispose()
    for fn in (config.get_settings, db.get_engine, db.get_sessionmaker):
        fn.cache_clear()


def _bundle(r: Records, patient_id: int, **kw: Any) -> dict[str, Any]:
    from backend.patients.models import Patient
    from backend.reports import fhir, service

    with r.sessionmaker() as s:
        h = service.history(db=s, patient=s.get(Patient, patient_id), pseudonymised=False)
        return fhir.bundle(h, **kw)


def _conditions(b: dict[str, Any]) -> list[str]:
    return [e["request"]["ifNoneExist"] for e in b["entry"]]


def test_bundle_is_a_validated_transaction_of_conditional_creates(records: Records) -> None:
    from fhir.resources.R4B.bundle import Bundle

    raw = _bundle(records, records.a1)
    bundle = Bundle.model_validate(raw)
    assert bundle.type == "transaction"
    counts = Counter(e["resource"]["resourceType"] for e in raw["entry"])
    # 3 sessions x 4 trials; 6 assessments, each with a total and 4 subtotals
    assert counts == {
        "Patient": 1,
        "BodyStructure": 1,
        "CodeSystem": 3,
        "Questionnaire": 2,
        "QuestionnaireResponse": 6,
        "Observation": 6 * 5 + 3 * 4,
        "Procedure": 3,
    }
    full_urls = {e["fullUrl"] for e in raw["entry"]}
    for e in raw["entry"]:
        req, res = e["request"], e["resource"]
        assert req["method"] == "POST" and req["url"] == res["resourceType"]
        assert "id" not in res  # the server assigns ids
        if res["resourceType"] in ("CodeSystem", "Questionnaire"):
            assert res["url"].startswith("https://fhir.clinic.example/rehab/")
            assert req["ifNoneExist"].startswith("url=https://fhir.clinic.example/rehab/")
        else:
            ident = res["identifier"]
            ident = ident if res["resourceType"] == "QuestionnaireResponse" else ident[0]
            assert ident["system"].startswith("https://fhir.clinic.example/rehab/sid/")
            assert req["ifNoneExist"].startswith("identifier=https://fhir.clinic.example/")
        # every reference points at an entry of the Bundle
        for ref in _references(res):
            assert ref in full_urls, ref
    patient = next(
        e["resource"] for e in raw["entry"] if e["resource"]["resourceType"] == "Patient"
    )
    assert patient["identifier"][0]["value"] == "SYN-001" and "name" not in patient
    assert patient["birthDate"] == "1961"


def _references(obj: Any) -> Iterator[str]:
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k == "reference" and isinstance(v, str):
                yield v
            else:
                yield from _references(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _references(v)


def test_conditional_identifiers_are_stable_unique_and_distinct_between_patients_and_sites(
    records: Records,
) -> None:
    first, again = _bundle(records, records.a1), _bundle(records, records.a1)
    assert _conditions(first) == _conditions(again)
    assert [e["fullUrl"] for e in first["entry"]] == [e["fullUrl"] for e in again["entry"]]
    assert len(set(_conditions(first))) == len(first["entry"])  # unique within one
    assert len({e["fullUrl"] for e in first["entry"]}) == len(first["entry"])
    shared = {c for c in _conditions(first) if c.startswith("url=")}  # CodeSystems, Questionnaires
    for other in (records.a2, records.b1):  # another patient; the same code in another site
        own = set(_conditions(_bundle(records, other))) - shared
        assert own and not own & set(_conditions(first))
    patient_b = _bundle(records, records.b1)["entry"][0]["resource"]
    patient_a = first["entry"][0]["resource"]
    assert patient_a["identifier"][0]["value"] == patient_b["identifier"][0]["value"]
    assert patient_a["identifier"][0]["system"] != patient_b["identifier"][0]["system"]


def test_item_scores_codes_body_site_and_ucum_units(records: Records) -> None:
    from backend.reports.fhir import BODY_SITE_EXTENSION, SNOMED, UCUM
    from sim.kinds import get_kind

    raw = _bundle(records, records.a1)
    by_type: dict[str, list[dict[str, Any]]] = {}
    for e in raw["entry"]:
        by_type.setdefault(e["resource"]["resourceType"], []).append(e["resource"])
    structure = by_type["BodyStructure"][0]
    assert structure["location"]["coding"][0] == {
        "system": SNOMED,
        "code": "53120007",
        "display": "Upper limb structure (body structure)",
    }
    assert structure["locationQualifier"][0]["coding"][0]["code"] == "24028007"  # right
    structure_url = next(e["fullUrl"] for e in raw["entry"] if e["resource"] is structure)
    for obs in by_type["Observation"]:
        site = obs["bodySite"]
        assert site["coding"][0]["code"] == "53120007"  # a body structure, not a qualifier
        assert site["extension"] == [
            {"url": BODY_SITE_EXTENSION, "valueReference": {"reference": structure_url}}
        ]
    responses = by_type["QuestionnaireResponse"]
    answers = [
        item["answer"][0]["valueInteger"] for g in responses[0]["item"] for item in g["item"]
    ]
    assert len(answers) == 33  # FMA-UE items
    totals = sorted(
        o["valueInteger"]
        for o in by_type["Observation"]
        if o["code"]["coding"][0]["code"] == "fmaue-motor-total"
    )
    assert totals == [20, 26, 32]
    simulated = [r for r in responses if "meta" in r]
    assert len(simulated) == 4  # interim and discharge of both instruments
    trials = [o for o in by_type["Observation"] if "partOf" in o]
    assert len(trials) == 12
    declared = {q.name: q.unit for q in get_kind("exo3d_fes").metrics}
    for obs in trials:
        assert obs["valueQuantity"]["system"] == UCUM and obs["valueQuantity"]["code"] == "rad"
        for c in obs["component"]:
            q = c["valueQuantity"]
            assert q["unit"] == declared[c["code"]["coding"][0]["code"]]
            assert q["system"] == UCUM
        codes = {
            c["code"]["coding"][0]["code"]: c["valueQuantity"]["code"] for c in obs["component"]
        }
        assert codes["peak_pulse_width_us"] == "us" and codes["hand_rms_error_m"] == "m"


def test_ucum_codes_of_declared_units() -> None:
    from backend.reports.fhir import ucum
    from sim.kinds import kinds

    assert ucum("Nm") == "N.m" and ucum("rad/s") == "rad/s" and ucum("us") == "us"
    assert ucum("furlong") is None
    declared = {q.unit for k in kinds().values() for q in k.metrics}
    assert {u for u in declared if ucum(u) is None} == set()


def test_an_invalid_resource_is_refused_never_exported() -> None:
    from backend.reports.fhir import InvalidFhirResource, validate

    good = {"resourceType": "Observation", "status": "final", "code": {"text": "x"}}
    validate({"resourceType": "Bundle", "type": "transaction", "entry": [{"resource": good}]})
    bad = {"resourceType": "Observation", "status": "final", "valueInteger": "many"}
    with pytest.raises(InvalidFhirResource, match="entry 0 \\(Observation\\)"):
        validate({"resourceType": "Bundle", "type": "transaction", "entry": [{"resource": bad}]})


def test_pseudonymised_bundle_shifts_dates_and_drops_the_birth_year(records: Records) -> None:
    from backend.patients.models import Patient
    from backend.reports import fhir, service

    with records.sessionmaker() as s:
        h = service.history(db=s, patient=s.get(Patient, records.a1), pseudonymised=True)
        plain = fhir.bundle(h)
        shifted = fhir.bundle(h, shift_days=-40)
    assert "birthDate" not in plain["entry"][0]["resource"]

    def days(b: dict[str, Any]) -> list[str]:
        return [
            e["resource"]["authored"]
            for e in b["entry"]
            if e["resource"]["resourceType"] == "QuestionnaireResponse"
        ]

    from datetime import date, timedelta

    assert [date.fromisoformat(d) - timedelta(days=40) for d in days(plain)] == [
        date.fromisoformat(d) for d in days(shifted)
    ]


def test_a_demo_patients_bundle_validates(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """`rehab demo` runs the real station code: the Bundle of its patient validates and
    every trial metric carries the unit its kind declares, UCUM-coded."""
    import io

    from sqlalchemy import select

    from backend import config, db
    from backend.cli import migrate
    from backend.patients.models import Patient
    from backend.reports import demo, fhir, service
    from backend.reports.fhir import UCUM
    from sim.kinds import get_kind
    from tests.conftest import configure

    configure(monkeypatch, tmp_path, f"sqlite:///{tmp_path / 'rehab.db'}")
    monkeypatch.setitem(demo.DEMO_PROTOCOL, "trials", 2)  # keep the test short
    migrate()
    try:
        with db.get_sessionmaker()() as s:
            demo.run_demo(db=s, out=io.StringIO(), patients=1)
            patient = s.scalar(select(Patient).where(Patient.code == "DEMO-01"))
            assert patient is not None
            h = service.history(db=s, patient=patient, pseudonymised=False)
            raw = fhir.bundle(h)
    finally:
        db.get_engine().dispose()
        for fn in (config.get_settings, db.get_engine, db.get_sessionmaker):
            fn.cache_clear()
    assert raw["type"] == "transaction" and all(
        e["request"]["method"] == "POST" for e in raw["entry"]
    )
    (kind,) = {x.kind for x in h.sessions}
    declared = {q.name: q.unit for q in get_kind(kind).metrics}
    trials = [e["resource"] for e in raw["entry"] if "partOf" in e["resource"]]
    assert len(trials) == sum(len(x.trials) for x in h.sessions) >= 18 * 2
    for obs in trials:
        assert obs["component"]
        for c in obs["component"]:
            q = c["valueQuantity"]
            assert q["unit"] == declared[c["code"]["coding"][0]["code"]] and q["system"] == UCUM
    simulated = [
        e["resource"]
        for e in raw["entry"]
        if e["resource"]["resourceType"] == "QuestionnaireResponse"
    ]
    assert len(simulated) == 6 and all(
        r["meta"]["tag"][0]["code"] == "simulated" for r in simulated
    )
