"""Protocol field titles: the dashboard's form labels, with the unit the name ends in."""

from __future__ import annotations

import pytest

from sim.kinds import kinds
from sim.protocol import field_title


@pytest.mark.parametrize(
    ("name", "title"),
    [
        ("max_pulse_width_us", "Max pulse width, µs"),
        ("speed_m_s", "Speed, m/s"),
        ("elbow_tone_nm_per_rad", "Elbow tone, Nm/rad"),
        ("load_n", "Load, N"),
        ("rest_s", "Rest, s"),
        ("ilc_lead_samples", "ILC lead samples"),
        ("newton_q", "Newton Q"),
        ("trials", "Trials"),
        ("speed", "Speed"),  # a unit's letters alone are no unit
    ],
)
def test_field_title_names_the_unit(name: str, title: str) -> None:
    assert field_title(name) == title


def test_every_protocol_schema_carries_the_generated_titles() -> None:
    for kind, declared in kinds().items():
        schema = declared.protocol.model_json_schema()
        for name, prop in schema["properties"].items():
            assert prop["title"] == field_title(name), (kind, name)
