"""A legacy exo3d_fes patient's controllers come from its own recorded tests (tracker #14).

A legacy patient has no population record: a clinical patient, or one of the
single-subject fidelity bench's participants. Its muscle models were once the
true parameters times a +-8 % spread with the delay copied; now they are fitted
to the isometric test recorded on the plant, as a population patient's are.
"""

from __future__ import annotations

import numpy as np

from sim.fidelity.exo3d_fes import participant
from sim.protocol import Exo3dFesProtocol
from sim.stations.exo3d_fes import Exo3dFesStation

MUSCLES = ("deltoid", "triceps")


def _legacy(
    seed: int, impairment: float = 1.0, tone: float = 1.0, context: dict | None = None
) -> Exo3dFesStation:
    protocol = Exo3dFesProtocol(
        trials=1,
        movement_s=2.0,
        padding_s=0.5,
        impairment=impairment,
        elbow_tone_nm_per_rad=tone,
        seed=seed,
    )
    return Exo3dFesStation(protocol, participant(seed), seed, context=context)


def test_two_legacy_patients_get_controllers_from_their_own_recordings() -> None:
    a, b = _legacy(0), _legacy(1)
    assert a.virtual_patient is None and b.virtual_patient is None
    assert a._true_params != b._true_params  # different hidden muscles
    for station in (a, b):
        assert set(station.identification_recordings) == set(MUSCLES)
        assert set(station.identification_fits) == set(MUSCLES)
        for name in MUSCLES:
            fit = station.identification_fits[name]
            assert fit.vaf_percent > 80.0
            # the controller's model is the fit's (peak over the nominal F_m at the test angle)
            for key in ("threshold_us", "natural_frequency_rad_s"):
                assert station.identified[name][key] == fit.params[key]
    assert a.identified != b.identified
    # b's plant given a's recordings: a's controllers exactly, whatever b's muscles are
    again = _legacy(1, context={"identification_recordings": a.identification_data()})
    assert again._true_params == b._true_params
    assert again.identified == a.identified


def test_the_controllers_parameters_are_not_the_truth_times_a_constant() -> None:
    for seed in (0, 1):
        station = _legacy(seed)
        for name in MUSCLES:
            true = station._true_params[name]
            model = station.identified[name]
            ratios = np.array([model[k] / true[k] for k in true])
            assert np.ptp(ratios) > 1e-3, (name, ratios)
            assert model["delay_s"] != true["delay_s"]  # not copied


def test_a_legacy_patients_closed_loop_does_not_read_the_protocols_patient() -> None:
    """The nominal patient of eq. (12): the same tests give the same one, whatever the plant."""
    a = _legacy(0, impairment=0.5, tone=1.0)
    b = _legacy(0, impairment=0.9, tone=2.5)
    assert a.effort_impairment != b.effort_impairment
    same = _legacy(
        0,
        impairment=0.9,
        tone=2.5,
        context={"identification_recordings": a.identification_data()},
    )
    assert same.identified == a.identified
    assert same.identified_dynamics == a.identified_dynamics
    loop_a, loop_same = a.closed_loop_model(), same.closed_loop_model()
    assert np.array_equal(loop_a.drive, loop_same.drive)
    # b's own tests give b's own tone, not the protocol's 2.5 Nm/rad
    assert b.arm_fit is not None
    assert b._nominal_patient().tone_stiffness_nm_per_rad == b.arm_fit.tone_nm_per_rad
