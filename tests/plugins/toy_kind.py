"""A test-only station kind, ``toy_joint``: one motorised hinge tracking a minimum-jerk reach.

A plugin as a third party writes one (``REHAB_STATION_PLUGINS=tests.plugins.toy_kind``): a
:class:`sim.station.BaseStation` filling in only the underscore hooks, a protocol and ``KIND``.
PD and a P-type ILC feedforward (the learning memory) drive the motor; unassisted trials run
with it off. The plant is deterministic: the seed is not used.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np
from pydantic import Field

from sim.kinds import StationKind, quantities
from sim.protocol import BaseProtocol
from sim.safety import SafetyLimits, SafetySupervisor
from sim.station import BaseStation, FloatArray, Tick, TrialPlan, TrialResult

PERIOD_S, WAIT_S, HOLD_S = 0.01, 0.2, 0.3
LINK_M, HEIGHT_M, KD, ILC_GAIN = 0.3, 0.5, 0.5, 0.5  # m, m, Nm s/rad, 1
XML = f"""<mujoco model="toy_joint"><option timestep="0.002" gravity="0 0 0"/><worldbody>
  <body name="link" pos="0 0 {HEIGHT_M}"><joint name="hinge" axis="0 0 1" damping="0.05"/>
    <geom type="capsule" fromto="0 0 0 {LINK_M} 0 0" size="0.02" mass="0.5"/></body></worldbody>
  <actuator><motor name="motor" joint="hinge" ctrlrange="-2 2" forcerange="-2 2"/></actuator>
</mujoco>"""


class ToyProtocol(BaseProtocol):
    trials: int = Field(3, ge=1, le=20, description="Number of assisted trials.")
    amplitude_rad: float = Field(1.0, gt=0.0, le=2.0, description="Reach of the movement, rad.")
    movement_s: float = Field(1.0, ge=0.2, le=5.0, description="Minimum-jerk movement time, s.")
    kp_nm_per_rad: float = Field(8.0, ge=0.0, le=50.0, description="PD stiffness, Nm/rad.")
    max_pulse_width_us: float = Field(0.0, ge=0.0, le=0.0, description="No stimulation: 0 us.")
    unassisted_tracking: bool = Field(True, description="A reach, motor off, at start and end.")


def plan(protocol: ToyProtocol, context: Mapping[str, Any] | None = None) -> list[TrialPlan]:
    """The assisted reaches, between two unassisted ones when asked."""
    trials = [TrialPlan("assisted", "assisted", f"reach_{protocol.amplitude_rad:g}")]
    trials *= protocol.trials
    if protocol.unassisted_tracking:
        free = ("unassisted", "free_reach")
        trials = [TrialPlan(free[0], "start", free[1]), *trials, TrialPlan(free[0], "end", free[1])]
    return trials


class ToyStation(BaseStation):
    kind = "toy_joint"
    control_period_s = PERIOD_S
    error_unit = "rad"
    sample_schema = {
        "t": ("s", "time since trial start"),
        "q_ref": ("rad", "reference angle (minimum jerk)"),
        "q": ("rad", "joint angle"),
        "tau_nm": ("Nm", "motor torque applied"),
    }

    def __init__(self, protocol: ToyProtocol) -> None:
        self.model = mujoco.MjModel.from_xml_string(XML)
        self.data = mujoco.MjData(self.model)
        limit = float(self.model.actuator_ctrlrange[0, 1])  # Nm, the motor's ctrlrange
        sup = SafetySupervisor(SafetyLimits(max_joint_torque_nm=limit))
        super().__init__(protocol=protocol, supervisor=sup, plan=plan(protocol))
        self.pose_bodies = [self.model.body("link").id]
        self._nstep = round(PERIOD_S / self.model.opt.timestep)
        self._t = np.arange(round((WAIT_S + protocol.movement_s + HOLD_S) / PERIOD_S)) * PERIOD_S
        s = np.clip((self._t - WAIT_S) / protocol.movement_s, 0.0, 1.0)
        self._ref = protocol.amplitude_rad * s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
        self._n, self._ff, self._learned = self._t.shape[0], np.zeros(self._t.shape[0]), 0

    def _begin(self, plan: TrialPlan) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self._buf = np.zeros((self._n, len(self.sample_schema)))

    def _tick(self) -> Tick:
        i, d, p, ref = self._i, self.data, self.protocol, self._ref
        t, q, qd = float(self._t[i]), float(d.qpos[0]), float(d.qvel[0])
        rate = (ref[min(i + 1, self._n - 1)] - ref[i]) / PERIOD_S
        pd = p.kp_nm_per_rad * (ref[i] - q) + KD * (rate - qd) + self._ff[i]
        wanted = 0.0 if self._current.label == "unassisted" else pd
        with self._lock:
            commands, events = self.supervisor.filter({"tau_nm": wanted}, t=t, joint_speeds=[qd])
            self._tripped = self._tripped or self.supervisor.latched
            d.ctrl[0] = commands["tau_nm"]
        self._buf[i] = (t, ref[i], q, commands["tau_nm"])
        mujoco.mj_step(self.model, d, nstep=self._nstep)
        self._i += 1
        phase = "wait" if t < WAIT_S else "move" if t < WAIT_S + p.movement_s else "hold"
        return Tick(t, phase, abs(float(ref[i]) - q), dict(commands), events, {"angle_rad": q})

    def _end(self, plan: TrialPlan) -> TrialResult:
        n = self._i
        cols = {name: self._buf[:n, j].copy() for j, name in enumerate(self.sample_schema)}
        err = cols["q_ref"] - cols["q"]
        rms = float(np.sqrt(np.mean(err**2)))
        if plan.label == "assisted" and not self._tripped and n == self._n:
            ahead = np.append(err[1:], err[-1])  # e_k(t + 1): the torque acts a period later
            self._ff = self._ff + ILC_GAIN * self.protocol.kp_nm_per_rad * ahead
            self._learned += 1
        final, peak = float(abs(err[-1])), float(np.max(np.abs(cols["tau_nm"])))
        metrics = {"rms_error_rad": rms, "final_error_rad": final, "peak_torque_nm": peak}
        return TrialResult(self._index, rms, {"hinge": rms}, metrics, cols, n * PERIOD_S)

    def applied_commands(self) -> dict[str, float]:
        return {"tau_nm": float(self.data.ctrl[0])}

    def _zero_commands(self) -> None:
        self.data.ctrl[0] = 0.0

    def _get_memory(self) -> dict[str, FloatArray]:
        return {"ilc_ff_nm": self._ff.copy(), "trials_learned": np.array([float(self._learned)])}

    def _set_memory(self, state: dict[str, FloatArray]) -> None:
        if state["ilc_ff_nm"].shape != self._ff.shape:
            raise ValueError(f"ilc_ff_nm must have shape {self._ff.shape}")
        self._ff = state["ilc_ff_nm"].copy()
        self._learned = int(state["trials_learned"].ravel()[0])

    def _pose_at(self, data: Any, samples: Mapping[str, FloatArray], i: int) -> None:
        data.qpos[0] = samples["q"][i]
        mujoco.mj_kinematics(self.model, data)

    def reference_position(self) -> FloatArray:
        angle = float(self._ref[min(self._i, self._n - 1)])
        return np.array([LINK_M * np.cos(angle), LINK_M * np.sin(angle), HEIGHT_M])


KIND = StationKind(
    name="toy_joint",
    title="Toy: one motorised hinge, PD and ILC on a minimum-jerk reach (tests only)",
    protocol=ToyProtocol,
    factory=lambda protocol, arm, seed, context: ToyStation(protocol),
    plan=plan,
    error_unit=ToyStation.error_unit,
    metrics=quantities(
        ("rms_error_rad", "rad", "RMS error", "RMS of reference - angle over the trial"),
        ("final_error_rad", "rad", "Final error", "|reference - angle| at the last sample"),
        ("peak_torque_nm", "Nm", "Peak torque", "largest |motor torque| applied"),
    ),
    commands=quantities(("tau_nm", "Nm", "Motor torque")),
    telemetry=quantities(("angle_rad", "rad", "Joint angle")),
    samples=ToyStation.sample_schema,
    unassisted_tasks={"free_reach": "The reach with the motor off"},
)
