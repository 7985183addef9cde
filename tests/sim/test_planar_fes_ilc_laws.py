"""planar_fes runs the baseline ILC laws of ``sim/ilc_extra.py`` (P-type, robust norm-optimal).

Selectable in the protocol like the paper's laws; each lowers the tracking error over
trials on a fixed virtual patient; the station's update of ``v`` is exactly the offline
law's on the trial's recorded elbow error (through the same shift bound); the stimulation
stays within the patient's maximum; bad gains are refused by the protocol, naming the field.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from sim.ilc import NormOptimal
from sim.ilc_extra import PType, RobustNormOptimal
from sim.population import draw
from sim.protocol import PlanarFesProtocol
from sim.station import run_trial
from sim.stations.planar_fes import MAX_REFERENCE_SHIFT_RAD, PlanarFesStation

NEW_LAWS = ("p_type", "robust_norm_optimal")
PATIENT = draw("unimpaired", 3)
MODEL = {
    "params": {
        "peak_torque_nm": 6.0,
        "threshold_us": 45.0,
        "saturation_us": 240.0,
        "natural_frequency_rad_s": 2.8,
        "delay_s": 0.02,
    },
    "age_days": 1.0,
}


def _station(law: str, trials: int, **fields: object) -> PlanarFesStation:
    protocol = PlanarFesProtocol(
        trials=trials,
        ilc_law=law,  # type: ignore[arg-type]
        assist_as_needed=False,
        identification="never",
        unassisted_tracking=False,
        participation=0.0,
        **fields,  # type: ignore[arg-type]
    )
    context = {"virtual_patient": PATIENT.record(), "muscle_model": MODEL}
    return PlanarFesStation(protocol, PATIENT.arm(), seed=5, context=context)


@pytest.mark.parametrize("law", NEW_LAWS)
def test_new_law_lowers_the_tracking_error_over_trials_on_a_fixed_patient(law: str) -> None:
    station = _station(law, 6)
    results = [run_trial(station, k)[0] for k in range(station.planned_trials)]
    rms = [r.rms_error for r in results]
    assert all(r.label == "assisted" and r.metrics["ilc_updated"] == 1.0 for r in results)
    # the first trial is feedback alone (v = reference): learning is what lowers the rest
    assert rms[-1] < 0.75 * rms[0], rms
    assert min(rms[3:]) < min(rms[:2]), rms


def test_the_robust_law_learns_slower_than_plain_norm_optimal_with_the_same_q() -> None:
    """beta < 1 takes a part of the norm-optimal step: trial 2 keeps more of trial 1's error."""
    second = {}
    for law in ("norm_optimal", "robust_norm_optimal"):
        station = _station(law, 2, robust_beta=0.3)
        second[law] = [run_trial(station, k)[0].rms_error for k in range(2)]
    assert second["norm_optimal"][0] == pytest.approx(second["robust_norm_optimal"][0])
    assert second["norm_optimal"][1] < second["robust_norm_optimal"][1] < second["norm_optimal"][0]


@pytest.mark.parametrize("law", NEW_LAWS)
def test_station_update_equals_the_offline_law_on_the_recorded_error(law: str) -> None:
    gain, beta, q = 0.35, 0.4, 20.0
    station = _station(law, 2, ilc_gain=gain, robust_beta=beta, norm_optimal_q=q)
    v0 = station.get_state().get("ilc_v_a20_slow")
    result, _ = run_trial(station, 0)
    v1 = station.get_state()["ilc_v_a20_slow"]
    ref = result.samples["elbow_ref"]
    if v0 is None:  # v starts as the task's reference
        v0 = ref.copy()
    e = result.samples["elbow_ref"] - result.samples["elbow"]  # the recorded (measured) error
    n = e.shape[0]
    offline: PType | RobustNormOptimal
    if law == "p_type":
        offline = PType(gain)
    else:
        a, b, c, d = station.nominal_plant.at(0)
        offline = RobustNormOptimal(a, b, c, d, q, 1.0, beta=beta, n_samples=n)
        # and it is beta times the plain norm-optimal step on the same model
        plain = NormOptimal(a, b, c, d, q, 1.0, n_samples=n).update(v0, e) - v0
        np.testing.assert_allclose(offline.update(v0, e) - v0, beta * plain, atol=1e-12)
    expected = np.clip(
        offline.update(v0, e), ref - MAX_REFERENCE_SHIFT_RAD, ref + MAX_REFERENCE_SHIFT_RAD
    )
    assert np.max(np.abs(v1 - v0)) > 1e-3  # the trial did learn something
    np.testing.assert_allclose(v1, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("law", NEW_LAWS)
def test_new_law_never_stimulates_above_the_patient_maximum(law: str) -> None:
    station = _station(law, 4, ilc_gain=1.5, robust_beta=1.0, max_pulse_width_us=90.0)
    results = [run_trial(station, k)[0] for k in range(station.planned_trials)]
    peaks = [float(r.samples["pw_triceps_us"].max()) for r in results]
    assert max(peaks) <= 90.0 + 1e-9
    assert any(r.metrics["saturated_share"] > 0.0 for r in results)  # the limit was reached


def test_default_law_and_parameters_are_unchanged() -> None:
    p = PlanarFesProtocol()
    assert (p.ilc_law, p.ilc_gain, p.ilc_lead_samples, p.norm_optimal_q) == (
        "phase_lead",
        0.2,
        35,
        30.0,
    )
    assert p.robust_beta == 0.5
    schema = PlanarFesProtocol.model_json_schema()["properties"]
    assert set(NEW_LAWS) <= set(schema["ilc_law"]["enum"])
    assert schema["robust_beta"]["title"] == "Robust beta"
    assert "beta" in schema["robust_beta"]["description"]


@pytest.mark.parametrize(
    ("fields", "loc", "message"),
    [
        ({"ilc_law": "p_type", "ilc_gain": 0.0}, "ilc_gain", "greater than 0"),
        ({"ilc_law": "p_type", "ilc_gain": -0.2}, "ilc_gain", "greater than 0"),
        ({"ilc_law": "p_type", "ilc_gain": 2.5}, "ilc_gain", "less than or equal to 2"),
        ({"ilc_law": "p_type", "ilc_gain": float("nan")}, "ilc_gain", "finite"),
        ({"ilc_law": "robust_norm_optimal", "robust_beta": 0.0}, "robust_beta", "greater than 0"),
        ({"ilc_law": "robust_norm_optimal", "robust_beta": 1.2}, "robust_beta", "less than or"),
        ({"ilc_law": "robust_norm_optimal", "norm_optimal_q": 0.0}, "norm_optimal_q", "greater"),
        ({"ilc_law": "pd_type"}, "ilc_law", "robust_norm_optimal"),
    ],
)
def test_protocol_refuses_bad_law_parameters_naming_the_field(
    fields: dict[str, object], loc: str, message: str
) -> None:
    with pytest.raises(ValidationError) as info:
        PlanarFesProtocol(**fields)  # type: ignore[arg-type]
    errors = info.value.errors()
    assert [e["loc"] for e in errors] == [(loc,)]
    assert message in errors[0]["msg"]
