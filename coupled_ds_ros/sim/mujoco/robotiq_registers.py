"""The Robotiq 2F-85 registers (POS, SPE, FOR, GTO → OBJ) driving the Menagerie 2F-85 of :mod:`.menagerie`.

Menagerie's 2F-85 has one actuator, ``2f85/fingers_actuator``: a position servo on the tendon that averages the
two driver joints, ``ctrl`` 0–255 → driver angle 0–0.8 rad (gain 0.8·100/255, kp 100, kv 10), its force clamped to
``forcerange`` (Menagerie: ±5). :class:`Robotiq2f85Registers` plays the gripper's controller on it, once per
physics step, as the URCap's registers describe the 2F-85 (:mod:`coupled_ds_ros.sim.fake_urcap`):

- **POS** 0 (open) … 255 (closed): the position the servo is walked to. Menagerie's ``ctrl`` is already in
  these counts; the gap is within 2.1 mm of ``85 (1 − POS/255)`` mm over the stroke (measured, see the tests).
- **SPE** 0 … 255 → 20 … 150 mm/s: the servo's set-point moves toward POS at that speed
  (:func:`~coupled_ds_ros.sim.fake_urcap.counts_per_s`), so the fingers close at it until they meet something
  (trailing the set-point by Menagerie's kv/kp = 0.1 s: 15 mm at 150 mm/s).
- **FOR** 0 … 255 → 20 … 235 N per pad (the datasheet's grip force): the actuator's force limit, the pad force
  divided by the linkage's measured ratio at the present driver angle (:data:`PAD_FORCE_PER_TENDON_FORCE`). Blocked
  by an object, the set-point runs on to POS and the servo pushes with that limit: a regulated grip force.
- **GTO** 1 moves, 0 holds the fingers where they are. A request starts from where the fingers are.
- **OBJ** 0 moving (or GTO 0); 2 stopped on an object while closing, 1 while opening (a 2F-85 geom touches a
  geom that is not the 2F-85's); 3 at the requested position, or stopped with nothing in the way (closed on
  nothing, the pads meet at ≈ 249 counts). Evaluated every step: an object that slips out sets the fingers
  moving again (0), and they end at the position (3).

Times in s, positions in counts (0 open … 255 closed) unless the name says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupled_ds_ros.sim.fake_urcap import (
    OBJ_AT_POSITION,
    OBJ_MOVING,
    OBJ_STOPPED_CLOSING,
    OBJ_STOPPED_OPENING,
    counts_per_s,
)
from coupled_ds_ros.sim.mujoco.menagerie import GRIPPER_ACTUATOR, GRIPPER_PREFIX

#: The 2F-85 datasheet's grip force range (N per pad) for FOR 0 … 255.
GRIP_FORCE_RANGE_N = (20.0, 235.0)
#: Pad normal force per unit of the actuator's tendon force against the driver angle (rad, ratio): the linkage's
#: lever, measured on Menagerie's 2F-85 squeezing a fixed box 82, 75, 65, 55, 45 and 30 mm wide with a 10 N
#: tendon force. Between 3 and 25 N it stays within ±8 % of these for boxes 30–82 mm wide; below 25 mm the
#: fingertips take part of the force (a 10 mm box gets 3.0 instead of 9.0 at 25 N): not calibrated there.
PAD_FORCE_PER_TENDON_FORCE: tuple[tuple[float, float], ...] = (
    (0.056, 10.85), (0.130, 10.05), (0.229, 9.34), (0.323, 8.96), (0.414, 8.75), (0.547, 8.65),
)
_RATIO_ANGLES, _RATIOS = (np.array(c) for c in zip(*PAD_FORCE_PER_TENDON_FORCE, strict=True))
#: Menagerie's driver angle at ctrl 255 (rad): counts = driver angle · 255 / this.
DRIVER_CLOSED_RAD = 0.8
#: The fingers count as stopped below this driver speed (rad/s) for :data:`SETTLE_S`.
STOPPED_RAD_S = 0.02
SETTLE_S = 0.02
#: Stopped within this many counts of POS is "at the requested position".
AT_POSITION_COUNTS = 3.0


def grip_force_n(force_register: int) -> float:
    """The pad force (N) a FOR value 0 … 255 asks for: 20 … 235 N, linear."""
    lo, hi = GRIP_FORCE_RANGE_N
    return lo + (hi - lo) * force_register / 255.0


@dataclass(frozen=True)
class Request:
    """One register write: POS, SPE, FOR (0 … 255) and GTO (0 / 1)."""

    pos: int
    spe: int
    force: int
    gto: int = 1

    def __post_init__(self) -> None:
        for name in ("pos", "spe", "force"):
            if not 0 <= getattr(self, name) <= 255:
                raise ValueError(f"{name.upper()} must be 0 … 255, got {getattr(self, name)}")
        if self.gto not in (0, 1):
            raise ValueError(f"GTO must be 0 or 1, got {self.gto}")


class Robotiq2f85Registers:
    """The 2F-85's registers on a model built by :func:`.menagerie.build_spec`; call :meth:`step` every step.

    Args:
        model: the compiled model (``mujoco.MjModel``); its gripper actuator's force range is set here.
        data: its ``mujoco.MjData``; the request starts from the fingers' present position.
    """

    def __init__(self, model, data) -> None:
        self.model = model
        self._act = model.actuator(GRIPPER_ACTUATOR).id
        self._drivers = [model.joint(f"{GRIPPER_PREFIX}{s}_driver_joint") for s in ("left", "right")]
        self._qadr = [int(j.qposadr[0]) for j in self._drivers]
        self._vadr = [int(j.dofadr[0]) for j in self._drivers]
        gripper_bodies = {b for b in range(model.nbody) if model.body(b).name.startswith(GRIPPER_PREFIX)}
        self._gripper_geom = np.array([model.geom_bodyid[g] in gripper_bodies for g in range(model.ngeom)])
        self.request = Request(pos=0, spe=255, force=0, gto=0)
        self.setpoint = self.position_counts(data)
        #: where the fingers were when the last request came (counts): above POS = the request opens
        self.start_counts = self.setpoint
        self._stopped_s = 0.0
        self.obj = OBJ_MOVING

    def command(self, request: Request, data) -> None:
        """Write the registers (as one ``SET POS … SPE … FOR … GTO …``); the motion starts at the next step,
        from where the fingers are (a set-point left ahead of fingers blocked by an object is dropped)."""
        self.request = request
        self.start_counts = self.setpoint = self.position_counts(data)  # from where the fingers are
        self._stopped_s = 0.0
        self.obj = OBJ_MOVING

    def position_counts(self, data) -> float:
        """The fingers' position (counts, 0 open … 255 closed) from the mean driver angle."""
        return float(np.mean(data.qpos[self._qadr])) * 255.0 / DRIVER_CLOSED_RAD

    def speed_counts_per_s(self, data) -> float:
        """The fingers' speed (counts/s, positive closing) from the mean driver velocity."""
        return float(np.mean(data.qvel[self._vadr])) * 255.0 / DRIVER_CLOSED_RAD

    def touching_object(self, data) -> bool:
        """A 2F-85 geom touches a geom that is not the 2F-85's (an object, the table, the arm)."""
        if data.ncon == 0:
            return False
        inside = self._gripper_geom[data.contact.geom[: data.ncon]]  # (ncon, 2): each side a 2F-85 geom?
        return bool(np.any(inside[:, 0] != inside[:, 1]))

    def step(self, data, dt_s: float) -> int:
        """Move the set-point by one step of ``dt_s``, set the actuator, update and return OBJ."""
        r = self.request
        driver_rad = 0.5 * (data.qpos[self._qadr[0]] + data.qpos[self._qadr[1]])
        ratio = float(np.interp(driver_rad, _RATIO_ANGLES, _RATIOS))
        tendon_n = grip_force_n(r.force) / ratio
        self.model.actuator_forcerange[self._act] = (-tendon_n, tendon_n)
        if r.gto == 1:
            step = counts_per_s(r.spe) * dt_s
            self.setpoint += float(np.clip(r.pos - self.setpoint, -step, step))
        data.ctrl[self._act] = self.setpoint
        self.obj = self._obj(data, dt_s)
        return self.obj

    def _obj(self, data, dt_s: float) -> int:
        r = self.request
        if r.gto == 0:
            return OBJ_MOVING
        speed = float(np.max(np.abs(data.qvel[self._vadr])))
        self._stopped_s = self._stopped_s + dt_s if speed < STOPPED_RAD_S else 0.0
        position = self.position_counts(data)
        if self._stopped_s >= SETTLE_S and abs(position - r.pos) <= AT_POSITION_COUNTS:
            return OBJ_AT_POSITION
        ramp_done = self.setpoint == r.pos
        if self._stopped_s >= SETTLE_S and abs(position - r.pos) > AT_POSITION_COUNTS:
            if self.touching_object(data):
                return OBJ_STOPPED_CLOSING if r.pos > self.start_counts else OBJ_STOPPED_OPENING
            if ramp_done:
                return OBJ_AT_POSITION  # as far as the fingers go with nothing in the way
        return OBJ_MOVING
