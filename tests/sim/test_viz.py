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
