"""Trial replays: a viser recording rebuilt from a trial's stored samples, cached on disk.

The stored joint trajectories are the source of truth. For a replay the station of
the trial's session is built again (same protocol and arm, so the same MuJoCo model),
``sim.viz.SceneStreamer`` adds its bodies to a private, short-lived
``viser.ViserServer``, and each stored sample's poses
(``Station.pose_from_samples``) go into the scene serializer with
``insert_sleep(dt)`` between samples. The ``.viser`` bytes are cached under
``REHAB_DATA_DIR/replays`` (trials never change once committed).

The standalone file is viser's own client page with the recording embedded
(``window.__VISER_EMBED_DATA__``), exactly what ``server.scene.as_html()`` writes;
it is assembled from the cached recording so it needs no second rebuild
(``as_html()`` also stops every active recorder of the server).
"""

from __future__ import annotations

import base64
import hashlib
import threading
from pathlib import Path

import numpy as np
import viser

from backend.config import get_settings
from backend.patients.models import Patient
from backend.sessions.models import RehabSession, Trial
from sim import samples as sample_codec
from sim.kinds import kinds
from sim.patient import ArmAnthropometrics
from sim.station import FloatArray

VISER_CLIENT = Path(viser.__file__).parent / "client" / "build" / "index.html"
#: at most this many frames per second of trial in a recording
REPLAY_FPS = 25.0
_LOCK = threading.Lock()


class ReplayUnavailable(Exception):
    """The trial's station cannot replay (no pose hook) or its samples lack the columns."""


def cache_dir() -> Path:
    path = get_settings().data_dir / "replays"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _cache_key(trial: Trial) -> str:
    """What a recording follows from: the trial, its stored samples, the viser version."""
    digest = hashlib.sha256(trial.samples).hexdigest()[:16]
    return f"trial-{trial.id}-{digest}-viser{viser.__version__}"


def _cache_path(trial: Trial) -> Path:
    return cache_dir() / f"{_cache_key(trial)}.viser"


def recording_etag(trial: Trial) -> str:
    """The recording's strong ETag, known without building it (nor reading the cache)."""
    from backend.http_cache import strong_etag

    return strong_etag("replay", _cache_key(trial))


def _reference(samples: dict[str, FloatArray], i: int) -> FloatArray | None:
    if all(f"ref_{ax}" in samples for ax in "xyz"):
        return np.array([samples[f"ref_{ax}"][i] for ax in "xyz"], dtype=np.float64)
    return None


def build_recording(*, session: RehabSession, patient: Patient, trial: Trial) -> bytes:
    """The ``.viser`` recording of one trial (rebuilt from its stored samples)."""
    from sim.viz import SceneStreamer, frame_camera

    kind = kinds().get(session.kind)
    if kind is None:
        raise ReplayUnavailable(f"station kind {session.kind!r} is not installed")
    arm = ArmAnthropometrics(
        upper_arm_length_m=patient.upper_arm_length_m,
        forearm_length_m=patient.forearm_length_m,
    )
    station = kind.build(session.protocol, arm)
    samples: dict[str, FloatArray] = {
        k: np.asarray(v, dtype=np.float64) for k, v in sample_codec.decode(trial.samples).items()
    }
    n = len(next(iter(samples.values()))) if samples else 0
    if n == 0:
        raise ReplayUnavailable(f"trial {trial.index} has no samples")
    try:
        station.pose_from_samples(samples, 0)
    except KeyError as exc:
        raise ReplayUnavailable(f"trial {trial.index} lacks the column {exc}") from None
    t = samples.get("t")
    times = (
        np.asarray(t, dtype=np.float64)
        if t is not None
        else np.arange(n) * float(station.control_period_s)
    )
    step = max(1, round((1.0 / REPLAY_FPS) / max(float(station.control_period_s), 1e-6)))
    with _LOCK:  # one build at a time: each holds a viser server and a MuJoCo model
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        try:
            server.gui.configure_theme(show_share_button=False, show_logo=False)
            frame_camera(server, station.pose_from_samples(samples, 0))
            streamer = SceneStreamer(server, station, station.model)
            rec = server.get_scene_serializer()
            last_t = float(times[0])
            for i in range(0, n, step):
                ref = _reference(samples, i)
                poses = station.pose_from_samples(samples, i)
                if i > 0:
                    rec.insert_sleep(max(0.0, float(times[i]) - last_t))
                    last_t = float(times[i])
                streamer.show(poses, ref if ref is not None else station.reference_position())
            rec.insert_sleep(0.5)
            return rec.serialize()
        finally:
            server.stop()


def recording(*, session: RehabSession, patient: Patient, trial: Trial) -> bytes:
    """The cached recording, built on first request."""
    path = _cache_path(trial)
    if path.exists():
        return path.read_bytes()
    data = build_recording(session=session, patient=patient, trial=trial)
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
    return data


def client_page() -> str:
    """viser's client page (the same build as the pinned viser package)."""
    return VISER_CLIENT.read_text()


def standalone_html(recording_bytes: bytes, *, title: str) -> str:
    """One HTML file that plays the recording offline (what ``scene.as_html()`` writes)."""
    page = client_page()
    b64 = base64.b64encode(recording_bytes).decode("ascii")
    inject = (
        f'<script>window.__VISER_EMBED_DATA__="{b64}";'
        "window.__VISER_EMBED_CONFIG__={darkMode:false};</script>"
    )
    head_end = page.index("</head>")
    page = page[:head_end] + inject + page[head_end:]
    return page.replace("<title>Viser</title>", f"<title>{title}</title>", 1)
