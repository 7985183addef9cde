"""Live 3-D view of a station in viser: one frame per body, geoms as static children.

Per tick only the body frames move (``update()``), inside ``server.atomic()``.
viser 1.1.1 has no capsule primitive, so capsules are built as meshes.
"""

from __future__ import annotations

import mujoco
import numpy as np
import numpy.typing as npt
import viser

from sim.station import BaseStation, BodyPose

__all__ = ["SceneStreamer", "capsule_mesh", "error_colour"]

FloatArray = npt.NDArray[np.float64]


def capsule_mesh(
    radius: float, half_length: float, segments: int = 16, rings: int = 6
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int32]]:
    """Vertices and triangles of a capsule along z, centred at the origin."""
    if not radius > 0 or not half_length >= 0:
        raise ValueError("capsule needs radius > 0 and half_length >= 0")
    verts: list[tuple[float, float, float]] = []
    # Latitude rings: top hemisphere, then bottom hemisphere (shifted by the half length).
    lats = [np.pi / 2 * (1 - i / rings) for i in range(rings + 1)]
    lats += [-np.pi / 2 * i / rings for i in range(rings + 1)]
    for k, lat in enumerate(lats):
        z_off = half_length if k <= rings else -half_length
        for j in range(segments):
            lon = 2 * np.pi * j / segments
            verts.append(
                (
                    radius * np.cos(lat) * np.cos(lon),
                    radius * np.cos(lat) * np.sin(lon),
                    z_off + radius * np.sin(lat),
                )
            )
    faces: list[tuple[int, int, int]] = []
    for k in range(len(lats) - 1):
        for j in range(segments):
            a = k * segments + j
            b = k * segments + (j + 1) % segments
            c = (k + 1) * segments + j
            d = (k + 1) * segments + (j + 1) % segments
            faces.append((a, c, b))
            faces.append((b, c, d))
    return np.asarray(verts, dtype=np.float32), np.asarray(faces, dtype=np.int32)


def error_colour(error_m: float, good_m: float = 0.01, bad_m: float = 0.05) -> tuple[int, int, int]:
    """Green at ``good_m`` or less, red at ``bad_m`` or more (paper 003, Fig. 16)."""
    x = (
        float(np.clip((error_m - good_m) / (bad_m - good_m), 0.0, 1.0))
        if np.isfinite(error_m)
        else 1.0
    )
    return (round(40 + 215 * x), round(200 - 160 * x), 60)


def frame_camera(server: viser.ViserServer, poses: list[BodyPose]) -> None:
    """Point new clients' camera at the bodies, from the front-right, all in view."""
    positions = np.array([p.position for p in poses])
    if positions.size == 0:
        return
    centre = positions.mean(axis=0)
    extent = max(0.6, float(np.ptp(positions, axis=0).max()))
    server.initial_camera.look_at = tuple(float(x) for x in centre)
    server.initial_camera.position = tuple(
        float(x) for x in centre + np.array([1.1, -1.3, 0.7]) * extent
    )


class SceneStreamer:
    """Mirror a station's MuJoCo bodies and its reference sphere in a viser scene.

    Parameters
    ----------
    server : viser.ViserServer
        The session's viser server.
    station : BaseStation
        Source of body poses and the reference position.
    model : mujoco.MjModel
        The station's plant, read once for its geoms.
    """

    def __init__(
        self, server: viser.ViserServer, station: BaseStation, model: mujoco.MjModel
    ) -> None:
        self.server = server
        self.station = station
        self.model = model
        self.frames: dict[str, viser.FrameHandle] = {}
        self._hand_geoms: list[viser.MeshHandle | viser.IcosphereHandle] = []
        self._hand_colour: tuple[int, int, int] | None = None
        scene = server.scene
        for b in range(1, model.nbody):
            name = model.body(b).name or f"body{b}"
            frame = scene.add_frame(f"/arm/{name}", show_axes=False)
            self.frames[name] = frame
            for g in range(model.ngeom):
                if model.geom_bodyid[g] != b:
                    continue
                self._add_geom(f"/arm/{name}/geom{g}", g, is_hand=name == "hand")
        self.reference = scene.add_icosphere(
            "/reference", radius=0.03, color=(60, 120, 255), opacity=0.6
        )
        # static extras of the station (e.g. a planned path polyline)
        station.add_scene_items(scene)
        # optional patient-view hooks (paper 003 Fig. 16): a ghost of the start
        # pose to reset to (``start_poses()``) and a score shown after each
        # trial (``score_text()``, None while there is none)
        self._score: tuple[str, viser.LabelHandle] | None = None
        self._score_panel: viser.GuiMarkdownHandle | None = None
        self._score_position = np.array([0.0, 0.0, 1.8])
        start_poses = station.start_poses()
        if start_poses is not None:
            self._add_start_ghost(start_poses)
        self.update()

    def _add_start_ghost(self, poses: list[BodyPose]) -> None:
        """Translucent copies of the moving bodies at their start poses."""
        m = self.model
        for pose in poses:
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, pose.name)
            if b <= 0 or m.body_weldid[b] == 0:  # static bodies need no ghost
                continue
            self.server.scene.add_frame(
                f"/ghost/{pose.name}", show_axes=False, position=pose.position, wxyz=pose.wxyz
            )
            for g in range(m.ngeom):
                if m.geom_bodyid[g] != b or m.geom_group[g] != 0:
                    continue
                size, pos, quat = m.geom_size[g], m.geom_pos[g], m.geom_quat[g]
                path = f"/ghost/{pose.name}/geom{g}"
                if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
                    self.server.scene.add_icosphere(
                        path,
                        radius=float(size[0]),
                        color=(200, 200, 220),
                        opacity=0.25,
                        position=pos,
                        wxyz=quat,
                    )
                elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
                    verts, faces = capsule_mesh(float(size[0]), float(size[1]))
                    self.server.scene.add_mesh_simple(
                        path,
                        verts,
                        faces,
                        color=(200, 200, 220),
                        opacity=0.25,
                        position=pos,
                        wxyz=quat,
                    )
        if poses:
            centre = np.mean([p.position for p in poses], axis=0)
            self._score_position = centre + np.array([0.0, 0.0, 0.45])

    def _update_score(self) -> None:
        self.show_score(self.station.score_text())

    def show_score(self, text: str | None) -> None:
        """Show the patient's score (None: leave what is shown)."""
        if text is None or (self._score is not None and self._score[0] == text):
            return
        if self._score is not None:
            self._score[1].remove()
        label = self.server.scene.add_label(
            "/score", text, position=self._score_position, font_screen_scale=1.6
        )
        self._score = (text, label)
        # the same in the side panel, where the page shows it as text
        if self._score_panel is None:
            self._score_panel = self.server.gui.add_markdown(f"**{text}**")
        else:
            self._score_panel.content = f"**{text}**"

    def _add_geom(self, path: str, g: int, *, is_hand: bool) -> None:
        m = self.model
        rgba = m.geom_rgba[g]
        colour = (int(255 * rgba[0]), int(255 * rgba[1]), int(255 * rgba[2]))
        pos = np.array(m.geom_pos[g], dtype=np.float64)
        quat = np.array(m.geom_quat[g], dtype=np.float64)
        size = m.geom_size[g]
        gtype = m.geom_type[g]
        handle: viser.MeshHandle | viser.IcosphereHandle
        if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
            handle = self.server.scene.add_icosphere(
                path, radius=float(size[0]), color=colour, position=pos, wxyz=quat
            )
        elif gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
            verts, faces = capsule_mesh(float(size[0]), float(size[1]))
            handle = self.server.scene.add_mesh_simple(
                path, verts, faces, color=colour, position=pos, wxyz=quat
            )
        else:  # other primitives are not used by the station plants
            return
        if is_hand:
            self._hand_geoms.append(handle)

    def update(self) -> None:
        """Push the current body poses, reference sphere and hand colour (and the score)."""
        self.show(self.station.body_poses(), self.station.reference_position())
        self._update_score()

    def show(self, poses: list[BodyPose], ref: FloatArray) -> None:
        """Push the given body poses and reference position (live ticks and replays)."""
        hand = next((p for p in poses if p.name == "hand"), None)
        colour = error_colour(float(np.linalg.norm(hand.position - ref))) if hand else None
        with self.server.atomic():
            for pose in poses:
                frame = self.frames.get(pose.name)
                if frame is not None:
                    frame.position = pose.position
                    frame.wxyz = pose.wxyz
            self.reference.position = ref
            if colour is not None and colour != self._hand_colour:
                for h in self._hand_geoms:
                    h.color = colour
                self._hand_colour = colour
