"""Clinical presets: each one a valid protocol of its kind, clinical fields that exist."""

from __future__ import annotations

import pytest

from sim.kinds import get_kind, kinds
from sim.presets import CLINICAL_FIELDS, PRESETS, SIMULATION_FIELDS, Preset, presets_for


@pytest.mark.parametrize("preset", PRESETS, ids=lambda p: f"{p.kind}:{p.name}")
def test_preset_is_a_valid_protocol_of_its_kind(preset: Preset) -> None:
    kind = get_kind(preset.kind)
    valid = kind.validate(dict(preset.protocol))
    dumped = valid.model_dump(mode="json")
    for key, value in preset.protocol.items():
        assert dumped[key] == value, key


def test_every_builtin_kind_has_presets_and_clinical_fields_of_its_protocol() -> None:
    for name, kind in kinds().items():
        if name not in CLINICAL_FIELDS:
            continue
        assert presets_for(name), name
        fields = set(kind.protocol.model_fields)
        assert set(CLINICAL_FIELDS[name]) <= fields, name
        # the clinical and the simulation fields are apart
        assert not set(CLINICAL_FIELDS[name]) & set(SIMULATION_FIELDS.get(name, ()))
        # every preset sets only clinical fields
        for p in presets_for(name):
            assert set(p.protocol) <= set(CLINICAL_FIELDS[name]), p.name


def test_preset_names_unique_per_kind() -> None:
    seen = [(p.kind, p.name) for p in PRESETS]
    assert len(seen) == len(set(seen))


def test_presets_for_unknown_kind_is_empty() -> None:
    assert presets_for("no_such_kind") == []


def test_simulation_fields_are_the_schemas_simulation_marks() -> None:
    # one source: the JSON schema the start form reads marks exactly these fields
    for name, fields in SIMULATION_FIELDS.items():
        schema = get_kind(name).protocol.model_json_schema()
        marked = tuple(
            key for key, prop in schema["properties"].items() if prop.get("group") == "simulation"
        )
        assert fields == marked, name
        assert fields, name
    # planar_fes: a population patient's participation replaces the protocol's
    assert "participation" in SIMULATION_FIELDS["planar_fes"]
