"""SceneStreamer mirrors the station's bodies in a real viser server."""

from __future__ import annotations

import numpy as np
import viser

from sim.patient import ArmAnthropometrics
from sim.protocol import Exo3dFesProtocol
from sim.stations.exo3d_fes import Exo3dFesStation
from sim.viz import SceneStreamer, capsule_mesh, error_colour


def test_capsule_mesh_spans_radius_and_length() -> None:
    verts, faces = capsule_mesh(0.05, 0.2)
    assert verts[:, 2].max() == np.float32(0.25) and verts[:, 2].min() == np.float32(-0.25)
    assert faces.max() < len(verts)


def test_error_colour_goes_from_green_to_red() -> None:
    good, bad = error_colour(0.0), error_colour(1.0)
    assert good[1] > good[0] and bad[0] > bad[1]


def test_streamer_follows_body_poses_and_reference() -> None:
    station = Exo3dFesStation(
        Exo3dFesProtocol(movement_s=2.0, padding_s=0.0), ArmAnthropometrics(), 0
    )
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        streamer = SceneStreamer(server, station, station.model)
        station.begin_trial(0)
        for _ in range(40):
            station.tick()
        streamer.update()
        hand = next(p for p in station.body_poses() if p.name == "hand")
        np.testing.assert_allclose(streamer.frames["hand"].position, hand.position)
        np.testing.assert_allclose(streamer.reference.position, station.reference_position())
    finally:
        server.stop()


def test_patient_view_shows_start_ghost_and_score_after_a_trial() -> None:
    from sim.station import run_trial

    station = Exo3dFesStation(
        Exo3dFesProtocol(movement_s=2.0, padding_s=0.0), ArmAnthropometrics(), 0
    )
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        streamer = SceneStreamer(server, station, station.model)
        assert streamer._score is None  # no score before the first trial
        run_trial(station, 0)
        streamer.update()
        assert streamer._score is not None and streamer._score[0].startswith("Score ")
        assert streamer._score[0].endswith("%")
        ghost = {p.name: p for p in station.start_poses()}
        # the sphere starts at the ghost hand (up to the identified deltoid axis error)
        assert np.linalg.norm(ghost["hand"].position - station.reference.hand[0]) < 0.03
    finally:
        server.stop()
