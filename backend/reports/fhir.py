"""FHIR R4 (4.0.1) export of a patient's record as one ``transaction`` Bundle.

A FHIR server (HAPI, Medplum, ...) takes the Bundle as it is: ``POST [base]`` with the
Bundle as body. Every entry is a conditional create (``request.method = POST`` and
``request.ifNoneExist`` on the resource's identifier, or on ``url`` for the canonical
resources), so posting the same export twice creates nothing new. Identifier systems
and canonical URLs live under the installation's ``REHAB_FHIR_BASE``; identifier values
carry the site code, so two sites (or two patients) never share one. References
between entries use the entries' ``fullUrl`` (``urn:uuid``, v5 of the identifier), which
the server rewrites to the ids it assigns.

Contents (codes and their sources: ``docs/INTEROPERABILITY.md``):

- Patient (the site's pseudonymous patient code, never a name);
- BodyStructure: the affected upper limb (SNOMED CT 53120007 *Upper limb structure*)
  with its laterality as ``locationQualifier`` (SNOMED CT 24028007 *Right*, 7771000
  *Left*); Observations and Procedures name it in ``bodySite`` (the body-structure
  code) with the core extension ``bodySite`` pointing at the BodyStructure;
- the local CodeSystems (FMA-UE and ARAT items, subtotals and totals have no LOINC or
  SNOMED CT codes; station kinds and trial metrics are this platform's own);
- a Questionnaire per instrument, one QuestionnaireResponse per assessment with every
  item score, one Observation per total and per subtotal (``derivedFrom`` the response);
- per session a Procedure, and per trial an Observation (``partOf`` the Procedure)
  whose value is the trial's RMS tracking error and whose components are its declared
  metrics, all as UCUM quantities (units from the station kind's declarations).

Every resource is validated with fhir.resources' R4B models before the Bundle is
returned; an invalid one raises :class:`InvalidFhirResource`, never a Bundle.
"""

from __future__ import annotations

import math
import uuid
from datetime import UTC, date, datetime, timedelta
from typing import Any
from urllib.parse import quote

from pydantic import ValidationError

from backend.assessments.instruments import CATALOGS
from backend.reports.service import AssessmentRow, History, SessionSummary, TrialRow
from sim.kinds import Quantity, get_kind

SNOMED = "http://snomed.info/sct"
UCUM = "http://unitsofmeasure.org"
OBSERVATION_CATEGORY = "http://terminology.hl7.org/CodeSystem/observation-category"
BODY_SITE_EXTENSION = "http://hl7.org/fhir/StructureDefinition/bodySite"
#: SNOMED CT body structure of every resource here (the trained and assessed arm)
UPPER_LIMB = ("53120007", "Upper limb structure (body structure)")
#: SNOMED CT laterality qualifiers (BodyStructure.locationQualifier)
LATERALITY = {
    "right": ("24028007", "Right (qualifier value)"),
    "left": ("7771000", "Left (qualifier value)"),
}
INSTRUMENT_NAMES = {"fmaue": "FMA-UE", "arat": "ARAT"}
PROCEDURE_STATUS = {
    "queued": "preparation",
    "starting": "preparation",
    "running": "in-progress",
    "paused": "on-hold",
    "estopped": "on-hold",
    "completed": "completed",
    "stopped": "stopped",
    "interrupted": "stopped",
    "failed": "stopped",
}
#: declared unit symbol (``sim.kinds.Quantity.unit``) -> UCUM code, where they differ
UCUM_CODES = {"Nm": "N.m", "N m": "N.m", "Nm/rad": "N.m/rad"}
#: unit symbols that are UCUM codes as they are
UCUM_SAME = frozenset(
    {"1", "%", "m", "cm", "mm", "s", "ms", "us", "rad", "deg", "N", "Hz", "J", "W", "kg"}
    | {"rad/s", "m/s", "cm/s", "mm/s", "rad/s2", "m/s2"}
)
TAG_SIMULATED = "simulated"
#: resources whose ``identifier`` is 0..1 (one Identifier, not a list)
SINGLE_IDENTIFIER = frozenset({"QuestionnaireResponse"})


class InvalidFhirResource(ValueError):
    """A resource failed fhir.resources' R4B validation: the export is refused."""


def ucum(unit: str) -> str | None:
    """The UCUM code of a declared unit symbol, or None when it has none here."""
    if unit in UCUM_CODES:
        return UCUM_CODES[unit]
    return unit if unit in UCUM_SAME else None


def quantity(value: float, unit: str) -> dict[str, Any]:
    """A FHIR Quantity; UCUM-coded when the unit has a UCUM code."""
    out: dict[str, Any] = {"value": _number(value), "unit": unit}
    code = ucum(unit)
    if code is not None:
        out |= {"system": UCUM, "code": code}
    return out


def _number(value: float) -> float | int:
    v = float(value)
    return int(v) if v.is_integer() and abs(v) < 2**53 else v


class Exporter:
    """Builds one patient's Bundle under ``base`` (``REHAB_FHIR_BASE``)."""

    def __init__(self, h: History, *, base: str, shift_days: int = 0) -> None:
        self.h = h
        self.base = base.rstrip("/")
        self.site = h.site_code
        self.shift = timedelta(days=shift_days)
        self.entries: list[dict[str, Any]] = []
        self.assessment_cs = f"{self.base}/CodeSystem/upper-limb-assessment"
        self.session_cs = f"{self.base}/CodeSystem/station-kind"
        self.metric_cs = f"{self.base}/CodeSystem/station-metric"
        self.tag_cs = f"{self.base}/CodeSystem/record-tag"

    # -- identifiers ---------------------------------------------------------------------

    def system(self, what: str) -> str:
        return f"{self.base}/sid/{what}"

    def identifier(self, what: str, *parts: object) -> dict[str, str]:
        value = ":".join(str(p) for p in (self.site, *parts))
        return {"system": self.system(what), "value": value}

    @staticmethod
    def full_url(key: str) -> str:
        return f"urn:uuid:{uuid.uuid5(uuid.NAMESPACE_URL, key)}"

    def add(self, resource: dict[str, Any], *, identifier: dict[str, str] | None = None) -> str:
        """Append a conditional create of ``resource``; returns its ``fullUrl``."""
        rtype = resource["resourceType"]
        if identifier is not None:
            if rtype in SINGLE_IDENTIFIER:
                resource["identifier"] = identifier
            else:
                resource["identifier"] = [identifier, *resource.get("identifier", [])]
            key = f"{identifier['system']}|{identifier['value']}"
            condition = f"identifier={quote(identifier['system'], safe=':/')}|" + quote(
                identifier["value"], safe=":"
            )
        else:  # canonical resources: keyed on their url
            key = resource["url"]
            condition = f"url={quote(resource['url'], safe=':/')}"
        full_url = self.full_url(key)
        self.entries.append(
            {
                "fullUrl": full_url,
                "resource": resource,
                "request": {"method": "POST", "url": rtype, "ifNoneExist": condition},
            }
        )
        return full_url

    # -- dates ---------------------------------------------------------------------------

    def day(self, d: date) -> str:
        return (d + self.shift).isoformat()

    def instant(self, t: datetime) -> str:
        if t.tzinfo is None:
            t = t.replace(tzinfo=UTC)
        return (t.astimezone(UTC) + self.shift).isoformat()

    # -- codes ---------------------------------------------------------------------------

    def coding(self, code: str, display: str) -> dict[str, str]:
        return {"system": self.assessment_cs, "code": code, "display": display}

    def body_site(self, structure_ref: str, side: str) -> dict[str, Any]:
        code, display = UPPER_LIMB
        return {
            "extension": [
                {"url": BODY_SITE_EXTENSION, "valueReference": {"reference": structure_ref}}
            ],
            "coding": [{"system": SNOMED, "code": code, "display": display}],
            "text": f"{side} upper limb",
        }

    def simulated_meta(self, simulated: bool) -> dict[str, Any]:
        if not simulated:
            return {}
        tag = {"system": self.tag_cs, "code": TAG_SIMULATED, "display": "simulated (rehab demo)"}
        return {"meta": {"tag": [tag]}}

    # -- resources -----------------------------------------------------------------------

    def code_systems(self) -> None:
        concepts: list[dict[str, Any]] = []
        for instrument, cat in CATALOGS.items():
            name = INSTRUMENT_NAMES[instrument]
            concepts.append({"code": total_code(instrument), "display": f"{cat.title}, total"})
            for group, label in cat.groups.items():
                concepts.append(
                    {"code": group_code(instrument, group), "display": f"{name} subtotal: {label}"}
                )
            for item in cat.items:
                concepts.append(
                    {"code": item_code(instrument, item.key), "display": f"{name} {item.label}"}
                )
        self.add(
            _code_system(
                self.assessment_cs,
                "UpperLimbAssessment",
                "FMA-UE and ARAT totals, subtotals and items (local codes: none exist in "
                "LOINC or SNOMED CT)",
                concepts,
            )
        )
        kinds = sorted({s.kind for s in self.h.sessions})
        trial_codes = [
            {"code": "trial", "display": "Training trial: RMS tracking error and metrics"}
        ]
        self.add(
            _code_system(
                self.session_cs,
                "StationKind",
                "Station kinds of the rehab station platform (local codes)",
                [{"code": k, "display": _kind_title(k)} for k in kinds] + trial_codes,
            )
        )
        metrics: dict[str, Quantity] = {}
        for k in kinds:
            for q in _kind_metrics(k):
                metrics.setdefault(q.name, q)
        names = sorted(
            {m for s in self.h.sessions for t in s.trials for m in t.metrics} | set(metrics)
        )
        self.add(
            _code_system(
                self.metric_cs,
                "StationMetric",
                "Trial metrics declared by the station kinds (local codes)",
                [
                    {"code": "rms_error", "display": "RMS tracking error of the trial"},
                    *[
                        {"code": n, "display": metrics[n].label if n in metrics else n}
                        for n in names
                        if n != "rms_error"
                    ],
                ],
            )
        )

    def questionnaire(self, instrument: str) -> None:
        cat = CATALOGS[instrument]
        groups = []
        for group, label in cat.groups.items():
            groups.append(
                {
                    "linkId": group,
                    "text": label,
                    "type": "group",
                    "code": [self.coding(group_code(instrument, group), label)],
                    "item": [
                        {
                            "linkId": item.key,
                            "text": item.label,
                            "type": "integer",
                            "required": True,
                            "code": [self.coding(item_code(instrument, item.key), item.label)],
                            "answerOption": [{"valueInteger": v} for v in item.allowed],
                        }
                        for item in cat.items
                        if item.group == group
                    ],
                }
            )
        self.add(
            {
                "resourceType": "Questionnaire",
                "url": self.questionnaire_url(instrument),
                "name": INSTRUMENT_NAMES[instrument].replace("-", ""),
                "title": cat.title,
                "status": "active",
                "subjectType": ["Patient"],
                "code": [self.coding(total_code(instrument), f"{cat.title}, total")],
                "item": groups,
            }
        )

    def questionnaire_url(self, instrument: str) -> str:
        return f"{self.base}/Questionnaire/{instrument}"

    def patient(self) -> str:
        p = self.h.patient
        out: dict[str, Any] = {"resourceType": "Patient", "active": p.archived_at is None}
        if p.sex in ("female", "male", "other", "unknown"):
            out["gender"] = p.sex
        if p.birth_year is not None and not self.h.pseudonymised:
            out["birthDate"] = f"{p.birth_year:04d}"
        ident = {
            "use": "usual",
            "system": self.system(f"patient-code/{self.site}"),
            "value": p.code,
        }
        return self.add(out, identifier=ident)

    def body_structure(self, patient_ref: str, side: str) -> str:
        code, display = UPPER_LIMB
        lat_code, lat_display = LATERALITY[side]
        return self.add(
            {
                "resourceType": "BodyStructure",
                "description": f"{side} upper limb",
                "location": {
                    "coding": [{"system": SNOMED, "code": code, "display": display}],
                    "text": "upper limb",
                },
                "locationQualifier": [
                    {
                        "coding": [{"system": SNOMED, "code": lat_code, "display": lat_display}],
                        "text": side,
                    }
                ],
                "patient": {"reference": patient_ref},
            },
            identifier=self.identifier("body-structure", self.h.patient.id, f"{side}-upper-limb"),
        )

    def assessment(self, a: AssessmentRow, patient_ref: str, structure_ref: str) -> None:
        cat = CATALOGS[a.instrument]
        name = INSTRUMENT_NAMES[a.instrument]
        meta = self.simulated_meta(a.simulated)
        qr_ref = self.add(
            {
                "resourceType": "QuestionnaireResponse",
                **meta,
                "questionnaire": self.questionnaire_url(a.instrument),
                "status": "completed",
                "subject": {"reference": patient_ref},
                "authored": self.day(a.assessed_on),
                "item": [
                    {
                        "linkId": group,
                        "text": label,
                        "item": [
                            {
                                "linkId": item.key,
                                "text": item.label,
                                "answer": [{"valueInteger": a.items[item.key]}],
                            }
                            for item in cat.items
                            if item.group == group and item.key in a.items
                        ],
                    }
                    for group, label in cat.groups.items()
                ],
            },
            identifier=self.identifier("assessment", a.id, f"v{a.version}"),
        )
        rows = [(total_code(a.instrument), f"{cat.title}, total", a.total)] + [
            (group_code(a.instrument, g), f"{name} subtotal: {label}", a.subtotals[g])
            for g, label in cat.groups.items()
            if g in a.subtotals
        ]
        for code, display, value in rows:
            self.add(
                {
                    "resourceType": "Observation",
                    **meta,
                    "status": "final",
                    "category": [_category("survey", "Survey")],
                    "code": {"coding": [self.coding(code, display)], "text": display},
                    "subject": {"reference": patient_ref},
                    "effectiveDateTime": self.day(a.assessed_on),
                    "valueInteger": value,
                    "bodySite": self.body_site(structure_ref, a.arm),
                    "derivedFrom": [{"reference": qr_ref}],
                    **({"note": [{"text": "simulated by rehab demo"}]} if a.simulated else {}),
                },
                identifier=self.identifier("assessment-score", a.id, f"v{a.version}", code),
            )

    def session(self, s: SessionSummary, patient_ref: str, structure_ref: str) -> None:
        start = s.started_at or s.created_at
        period: dict[str, str] = {"start": self.instant(start)}
        if s.finished_at is not None:
            period["end"] = self.instant(s.finished_at)
        side = self.h.patient.affected_side
        proc_ref = self.add(
            {
                "resourceType": "Procedure",
                "status": PROCEDURE_STATUS.get(s.status, "unknown"),
                "code": {
                    "coding": [
                        {"system": self.session_cs, "code": s.kind, "display": _kind_title(s.kind)}
                    ],
                    "text": f"Upper-limb training session {s.number} ({s.kind})",
                },
                "subject": {"reference": patient_ref},
                "performedPeriod": period,
                "bodySite": [self.body_site(structure_ref, side)],
                "note": [
                    {
                        "text": (
                            f"{len(s.trials)} of {s.trials_total} trials; "
                            f"safety events {len(s.safety_events)}"
                        )
                    }
                ],
            },
            identifier=self.identifier("session", s.id),
        )
        units = {q.name: q.unit for q in _kind_metrics(s.kind)}
        for t in s.trials:
            self.trial(s, t, units, patient_ref, proc_ref, structure_ref, side)

    def trial(
        self,
        s: SessionSummary,
        t: TrialRow,
        units: dict[str, str],
        patient_ref: str,
        proc_ref: str,
        structure_ref: str,
        side: str,
    ) -> None:
        components = [
            {
                "code": {
                    "coding": [{"system": self.metric_cs, "code": name}],
                    "text": name,
                },
                "valueQuantity": quantity(value, units[name]),
            }
            for name, value in sorted(t.metrics.items())
            if name in units and isinstance(value, int | float) and math.isfinite(value)
        ]
        out: dict[str, Any] = {
            "resourceType": "Observation",
            "status": "final",
            "category": [_category("procedure", "Procedure")],
            "code": {
                "coding": [{"system": self.metric_cs, "code": "rms_error"}],
                "text": f"Trial {t.index + 1} ({t.label}): RMS tracking error",
            },
            "subject": {"reference": patient_ref},
            "partOf": [{"reference": proc_ref}],
            "effectivePeriod": {
                "start": self.instant(t.started_at),
                "end": self.instant(t.ended_at),
            },
            "bodySite": self.body_site(structure_ref, side),
            "component": components,
        }
        unit = t.error_unit or s.error_unit or "1"
        if math.isfinite(t.rms_error):
            out["valueQuantity"] = quantity(t.rms_error, unit)
        else:
            out["dataAbsentReason"] = {"text": "not a finite number"}
        self.add(out, identifier=self.identifier("trial", s.id, t.index))

    def bundle(self) -> dict[str, Any]:
        patient_ref = self.patient()
        structures = {
            side: self.body_structure(patient_ref, side)
            for side in sorted({self.h.patient.affected_side} | {a.arm for a in self.h.assessments})
        }
        self.code_systems()
        for instrument in CATALOGS:
            self.questionnaire(instrument)
        for a in self.h.assessments:
            self.assessment(a, patient_ref, structures[a.arm])
        for s in self.h.sessions:
            self.session(s, patient_ref, structures[self.h.patient.affected_side])
        out = {
            "resourceType": "Bundle",
            "type": "transaction",
            "timestamp": self.h.generated_at.astimezone(UTC).isoformat(timespec="seconds"),
            "entry": self.entries,
        }
        validate(out)
        return out


def _code_system(url: str, name: str, title: str, concepts: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "resourceType": "CodeSystem",
        "url": url,
        "name": name,
        "title": title,
        "status": "active",
        "content": "complete",
        "caseSensitive": True,
        "count": len(concepts),
        "concept": concepts,
    }


def _category(code: str, display: str) -> dict[str, Any]:
    return {"coding": [{"system": OBSERVATION_CATEGORY, "code": code, "display": display}]}


def _kind_metrics(kind: str) -> tuple[Quantity, ...]:
    try:
        return get_kind(kind).metrics
    except KeyError:
        return ()


def _kind_title(kind: str) -> str:
    try:
        return get_kind(kind).title
    except KeyError:
        return kind


def total_code(instrument: str) -> str:
    return "fmaue-motor-total" if instrument == "fmaue" else "arat-total"


def group_code(instrument: str, group: str) -> str:
    return f"{instrument}-{group.lower()}"


def item_code(instrument: str, key: str) -> str:
    return f"{instrument}-{key.replace('.', '-').replace('_', '-').lower()}"


def validate(bundle_json: dict[str, Any]) -> None:
    """Validate the Bundle and every resource in it with fhir.resources' R4B models."""
    from fhir.resources.R4B import get_fhir_model_class

    for n, entry in enumerate(bundle_json.get("entry", [])):
        resource = entry["resource"]
        try:
            get_fhir_model_class(resource["resourceType"]).model_validate(resource)
        except (ValidationError, KeyError, ValueError) as exc:
            raise InvalidFhirResource(
                f"entry {n} ({resource.get('resourceType')}) is not valid FHIR R4B: {exc}"
            ) from exc
    try:
        get_fhir_model_class("Bundle").model_validate(bundle_json)
    except (ValidationError, ValueError) as exc:
        raise InvalidFhirResource(f"the Bundle is not valid FHIR R4B: {exc}") from exc


def bundle(h: History, *, base: str | None = None, shift_days: int = 0) -> dict[str, Any]:
    """The patient's transaction Bundle as JSON-ready dicts (validated).

    ``base`` defaults to ``REHAB_FHIR_BASE``; ``shift_days`` moves every date (a
    pseudonymised export's per-patient offset, ``backend.reports.research``).
    """
    if base is None:
        from backend.config import get_settings

        base = get_settings().fhir_base
    return Exporter(h, base=base, shift_days=shift_days).bundle()
