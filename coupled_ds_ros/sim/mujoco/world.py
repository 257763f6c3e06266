"""The physics world: the UR5e behind its velocity/position interface, the 2F-85, the bottle, the person.

No ROS here. The scene is :mod:`.scene` (MuJoCo Menagerie's UR5e and Robotiq 2F-85, docs/physics_models.md).
Frames: the MuJoCo world is the robot's ``base_link`` (z up, table top at z = 0); joint vectors in UR joint
order (:data:`~coupled_ds_ros.core.kinematics.UR_JOINT_NAMES`, which is also the model order), rad and rad/s;
positions m; quaternions scalar-first ``[w, x, y, z]``; forces N, torques N m; time s (``data.time``, from 0).

- Velocity interface: :meth:`PhysicsWorld.command_velocity` sets the commanded joint velocities, which
  **persist** until the next command (the UR ``forward_velocity_controller``). Position streaming:
  :meth:`PhysicsWorld.command_position` (``forward_position_controller``) moves the servo set-point.
- Gripper: the 2F-85's registers (:class:`~.robotiq_registers.Robotiq2f85Registers`, played every physics step):
  :meth:`gripper_request` writes POS / SPE / FOR / GTO as the socket backend does; :meth:`close_gripper` /
  :meth:`open_gripper` take a speed (20–150 mm/s) and a force (20–235 N per pad) and write the registers that
  ask for them; :meth:`gripper_status` reads OBJ (stopped on an object, at the position, moving).
- The TCP (:meth:`tcp_pose`) is the controller's: ``tool0`` + ``ROBOTIQ_2F85_TCP_OFFSET_M``
  (core/kinematics.py), so a pose error here is the error the controller sees.
- Hand: :meth:`set_hand_pose` moves the mocap hand; while :attr:`hand_holding`, the bottle is welded to it;
  :meth:`release_bottle` lets go (the bottle is then free to stand, tip, slide, be knocked). The hand and
  forearm collide with the robot: :meth:`person_contact_n`.
- Contacts: :meth:`contacts` (forces on the bottle), :meth:`self_contacts` (robot on robot, robot on table),
  :meth:`person_contact_n`, all from one pass over this step's contacts.
- Pushes: :meth:`push` schedules a force (and torque) on a link's or the bottle's centre of mass, or at a point
  offset from it, for a duration (``xfrc_applied``).
- The Vicon view: :meth:`visible_markers` casts a ray from each marker to each Vicon camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.kinematics import ROBOTIQ_2F85_TCP_OFFSET_M, UR_JOINT_NAMES
from coupled_ds_ros.sim.fake_urcap import OBJ_MOVING, OBJ_STOPPED_CLOSING
from coupled_ds_ros.sim.mujoco.menagerie import ARM_LINKS, GRIPPER_PREFIX, TOOL0_SITE, pad_face_centres_world_m
from coupled_ds_ros.sim.mujoco.robotiq_registers import Request, Robotiq2f85Registers
from coupled_ds_ros.sim.mujoco.scene import (
    BOTTLE_BODY,
    BOTTLE_GEOM,
    FORCE_RANGE_N,
    HAND_BODY,
    PERSON_GEOMS,
    SPEED_RANGE_M_S,
    STROKE_M,
    SceneConfig,
    build_model,
)

#: Arm links a push can act on (bodies of the scene); :data:`PUSH_TARGETS` adds the bottle.
PUSH_LINKS = ("upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")
PUSH_TARGETS = (*PUSH_LINKS, BOTTLE_BODY)
#: The 2F-85's pads: Menagerie's two boxes per finger.
PAD_GEOMS = {"left": (GRIPPER_PREFIX + "left_pad1", GRIPPER_PREFIX + "left_pad2"),
             "right": (GRIPPER_PREFIX + "right_pad1", GRIPPER_PREFIX + "right_pad2")}

#: Vicon camera positions (m, world): eight cameras on a ring of radius 2.5 m, 2.4 m high, around the table.
VICON_CAMERAS_M = tuple(
    (0.4 + 2.5 * math.cos(a), 2.5 * math.sin(a), 2.4) for a in np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False)
)
#: What blocks a Vicon ray: the visible geoms (groups 1 and 2: the robot's meshes, the person, the table), not the
#: robot's collision shapes (group 3), which lie inside the meshes.
_RAY_GROUPS = np.array([0, 1, 1, 0, 0, 0], dtype=np.uint8)


@dataclass(frozen=True)
class Push:
    """A force (N) and torque (N m), world frame, on ``link``'s centre of mass from ``t_s`` for ``duration_s``.

    ``point_offset_m``: where the force acts, as a world-frame offset from the centre of mass (m); the torque
    ``offset × force`` is added (a bump low on the bottle slides it where one at its centre of mass tips it).
    """

    t_s: float
    duration_s: float
    link: str
    force_n: tuple[float, float, float]
    torque_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    point_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def magnitude_n(self) -> float:
        return float(np.linalg.norm(self.force_n))

    @property
    def wrench(self) -> np.ndarray:
        """``[force (3), torque about the centre of mass (3)]``, world frame (N, N m)."""
        f = np.asarray(self.force_n, dtype=float)
        return np.concatenate([f, np.asarray(self.torque_nm, dtype=float) + np.cross(self.point_offset_m, f)])


class GripperStatus(NamedTuple):
    """Gap between the pads' contact faces (m), finger speed (m/s, gap), ``moving`` (OBJ 0 with GTO 1),
    ``object_detected`` (OBJ 2: stopped on an object while closing, as the real 2F-85 reports it), ``closing``
    (the last request was toward closed)."""

    gap_m: float
    speed_m_s: float
    moving: bool
    object_detected: bool
    closing: bool


class Contacts(NamedTuple):
    """Normal forces (N) on the bottle this step: from the pads (left, right), from any other robot
    geometry, and from the table."""

    left_pad_n: float
    right_pad_n: float
    other_robot_n: float
    table_n: float

    @property
    def robot_n(self) -> float:
        return self.left_pad_n + self.right_pad_n + self.other_robot_n


class _ContactPass(NamedTuple):
    """One pass over a step's contacts (see :meth:`PhysicsWorld.contacts`)."""

    bottle: Contacts
    person_n: float
    self_contacts: tuple[tuple[str, str, float], ...]


def register_for_speed(speed_m_s: float) -> int:
    """The SPE value (0–255) for a gap speed (m/s, 20–150 mm/s), nearest count."""
    lo, hi = SPEED_RANGE_M_S
    return round(255.0 * (speed_m_s - lo) / (hi - lo))


def register_for_force(force_n: float) -> int:
    """The FOR value (0–255) for a grip force per pad (N, 20–235 N), nearest count."""
    lo, hi = FORCE_RANGE_N
    return round(255.0 * (force_n - lo) / (hi - lo))


class PhysicsWorld:
    """See the module docstring.

    Args:
        config: the scene (the bottle is ``config.bottle``).
        q0_rad: initial arm joint positions (6,), UR order.
        bottle_pose: initial bottle pose ``(p (3,) m, q (4,) wxyz)``; default: upright at the config's start.
        hand_holding: the bottle starts welded to the hand (which starts at the bottle pose).
    """

    def __init__(
        self,
        config: SceneConfig | None = None,
        q0_rad: np.ndarray | None = None,
        bottle_pose: tuple[np.ndarray, np.ndarray] | None = None,
        hand_holding: bool = False,
    ) -> None:
        self.config = config or SceneConfig()
        self.model = build_model(self.config)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._jid = np.array([m.joint(n).id for n in UR_JOINT_NAMES])
        self._qadr = m.jnt_qposadr[self._jid]
        self._vadr = m.jnt_dofadr[self._jid]
        self._servo = np.array([m.actuator(f"{n}_servo").id for n in UR_JOINT_NAMES])
        self._damper = np.array([m.actuator(f"{n}_damper").id for n in UR_JOINT_NAMES])
        self._servo_act = m.actuator_actadr[self._servo]
        self._bottle_body = m.body(BOTTLE_BODY).id
        self._bottle_qadr = m.jnt_qposadr[m.joint("bottle_free").id]
        self._bottle_geom = m.geom(BOTTLE_GEOM).id
        self._table_geom = m.geom("table").id
        self._pad_side = np.zeros(m.ngeom, dtype=np.int8)  # 1 left pad, 2 right pad
        for k, side in enumerate(("left", "right"), start=1):
            for name in PAD_GEOMS[side]:
                self._pad_side[m.geom(name).id] = k
        self._pads = tuple(m.geom(n).id for side in ("left", "right") for n in PAD_GEOMS[side])
        robot_bodies = {m.body(n).id for n in ("base", *ARM_LINKS)}
        gripper_bodies = {b for b in range(m.nbody) if m.body(b).name.startswith(GRIPPER_PREFIX)}
        collides = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        self._gripper_geom = np.array([m.geom_bodyid[g] in gripper_bodies for g in range(m.ngeom)]) & collides
        self._robot_geom = np.array([m.geom_bodyid[g] in robot_bodies for g in range(m.ngeom)]) & collides
        self._robot_geom |= self._gripper_geom
        self._person_geom = np.zeros(m.ngeom, dtype=bool)
        self._person_geom[[m.geom(n).id for n in PERSON_GEOMS]] = True
        self._hand_mocap = m.body_mocapid[m.body(HAND_BODY).id]
        self._weld = m.equality("hand_grip").id
        self._tool0_site = m.site(TOOL0_SITE).id
        self._tcp_in_tool0 = np.array(ROBOTIQ_2F85_TCP_OFFSET_M, dtype=float)
        self._markers = [m.site(f"marker_{k}").id for k in range(len(self.config.markers_o))]
        self.effort_limit_nm = np.array(m.jnt_actfrcrange[self._jid, 1])
        self.velocity_limit_rad_s = math.pi
        self._push_bodies = {name: m.body(name).id for name in PUSH_TARGETS}
        self._pushes: list[Push] = []
        self.pushes_applied: list[Push] = []
        self._contact_pass: tuple[float, _ContactPass] | None = None
        self._force6 = np.zeros(6)

        q0 = np.zeros(6) if q0_rad is None else np.asarray(q0_rad, dtype=float)
        self.data.qpos[self._qadr] = q0
        self.data.act[self._servo_act] = q0
        if bottle_pose is None:
            p_b = np.array(self.config.bottle_start_xyz_m)
            q_b = quat.IDENTITY.copy()
        else:
            p_b, q_b = (np.asarray(x, dtype=float) for x in bottle_pose)
        self.data.qpos[self._bottle_qadr:self._bottle_qadr + 3] = p_b
        self.data.qpos[self._bottle_qadr + 3:self._bottle_qadr + 7] = quat.normalize(q_b)
        self.data.mocap_pos[self._hand_mocap] = p_b
        self.data.mocap_quat[self._hand_mocap] = quat.normalize(q_b)
        self.data.eq_active[self._weld] = 1 if hand_holding else 0
        mujoco.mj_forward(self.model, self.data)
        self.gripper = Robotiq2f85Registers(self.model, self.data)

    # ------------------------------------------------------------------ arm interface

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def command_velocity(self, qdot_rad_s: np.ndarray) -> None:
        """Joint velocity command (6,), rad/s, UR order; it persists until the next command."""
        v = np.asarray(qdot_rad_s, dtype=float)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise ValueError(f"velocity command needs 6 finite values, got {v}")
        self.data.ctrl[self._servo] = v
        self.data.ctrl[self._damper] = v

    def command_position(self, q_rad: np.ndarray) -> None:
        """Position streaming (6,), rad, UR order: the servo set-point jumps there and holds."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"position command needs 6 finite values, got {q}")
        lo, hi = self.model.actuator_actrange[self._servo].T
        self.data.act[self._servo_act] = np.clip(q, lo, hi)
        self.data.ctrl[self._servo] = 0.0
        self.data.ctrl[self._damper] = 0.0

    @property
    def q_rad(self) -> np.ndarray:
        return self.data.qpos[self._qadr].copy()

    @property
    def qdot_rad_s(self) -> np.ndarray:
        return self.data.qvel[self._vadr].copy()

    @property
    def command_rad_s(self) -> np.ndarray:
        """The persisting velocity command (6,), rad/s."""
        return self.data.ctrl[self._servo].copy()

    def torque_demand_nm(self) -> np.ndarray:
        """What the servo asks of each joint before the torque limit clips it (6,), N m: set-point
        spring + velocity damper + gravity compensation."""
        d = self.data
        return d.actuator_force[self._servo] + d.actuator_force[self._damper] + d.qfrc_gravcomp[self._vadr]

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The controller's TCP (tool0 + ``ROBOTIQ_2F85_TCP_OFFSET_M``) in the base frame:
        ``(p (3,) m, q (4,) wxyz, w ≥ 0)``."""
        xmat = self.data.site_xmat[self._tool0_site]
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, xmat)  # scalar-first, as ours
        p = self.data.site_xpos[self._tool0_site] + xmat.reshape(3, 3) @ self._tcp_in_tool0
        return p, (-q if q[0] < 0 else q)

    # ------------------------------------------------------------------ gripper

    def gripper_request(self, request: Request) -> None:
        """Write the 2F-85's registers (POS, SPE, FOR, GTO) as one ``SET``; the fingers move from the next step."""
        self.gripper.command(request, self.data)

    def close_gripper(self, speed_m_s: float = 0.15, force_n: float = 146.5) -> None:
        """Close fully (POS 255) at ``speed_m_s`` (gap, 0.02–0.15 m/s) with ``force_n`` (20–235 N per pad)."""
        self._gripper_command(speed_m_s, force_n, pos=255)

    def open_gripper(self, speed_m_s: float = 0.15, force_n: float = 146.5) -> None:
        """Open fully (POS 0) at ``speed_m_s``."""
        self._gripper_command(speed_m_s, force_n, pos=0)

    def _gripper_command(self, speed_m_s: float, force_n: float, pos: int) -> None:
        if not SPEED_RANGE_M_S[0] <= speed_m_s <= SPEED_RANGE_M_S[1]:
            raise ValueError(f"gripper speed {speed_m_s} m/s outside the 2F-85's {SPEED_RANGE_M_S}")
        if not FORCE_RANGE_N[0] <= force_n <= FORCE_RANGE_N[1]:
            raise ValueError(f"gripper force {force_n} N outside the 2F-85's {FORCE_RANGE_N}")
        self.gripper_request(Request(pos=pos, spe=register_for_speed(speed_m_s), force=register_for_force(force_n)))

    def gripper_status(self) -> GripperStatus:
        """The fingers now (see :class:`GripperStatus`)."""
        g = self.gripper
        left, right = pad_face_centres_world_m(self.model, self.data)
        gap = float(np.linalg.norm(right - left))
        speed = g.speed_counts_per_s(self.data) * STROKE_M / 255.0
        return GripperStatus(gap, speed, g.request.gto == 1 and g.obj == OBJ_MOVING, g.obj == OBJ_STOPPED_CLOSING,
                             g.request.pos > g.start_counts)

    # ------------------------------------------------------------------ bottle and hand

    def bottle_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Bottle frame O in the base frame: ``(p (3,) m, q (4,) wxyz)``."""
        a = self._bottle_qadr
        return self.data.qpos[a:a + 3].copy(), self.data.qpos[a + 3:a + 7].copy()

    def bottle_tilt_rad(self) -> float:
        """Angle between the bottle axis and the vertical (rad)."""
        _, q = self.bottle_pose()
        z = quat.rotate(q, np.array([0.0, 0.0, 1.0]))
        return float(math.acos(max(-1.0, min(1.0, z[2]))))

    def set_hand_pose(self, p_m: np.ndarray, q_wxyz: np.ndarray) -> None:
        """Move the person's hand (mocap); while holding, the bottle follows through the weld."""
        self.data.mocap_pos[self._hand_mocap] = p_m
        self.data.mocap_quat[self._hand_mocap] = q_wxyz

    @property
    def hand_holding(self) -> bool:
        return bool(self.data.eq_active[self._weld])

    def release_bottle(self) -> None:
        """The person lets go."""
        self.data.eq_active[self._weld] = 0

    # ------------------------------------------------------------------ contacts

    def contacts(self) -> Contacts:
        """Normal forces on the bottle now (see :class:`Contacts`)."""
        return self._contacts_now().bottle

    def person_contact_n(self) -> float:
        """Total normal force (N) between the robot and the person's hand and forearm now."""
        return self._contacts_now().person_n

    def self_contacts(self) -> list[tuple[str, str, float]]:
        """Robot on robot (arm–arm, gripper–arm; not inside the 2F-85's linkage) and robot on table contacts now:
        ``(geom 1, geom 2, normal force N)``."""
        return list(self._contacts_now().self_contacts)

    def _contacts_now(self) -> _ContactPass:
        """One pass over the step's contacts, cached until the world steps."""
        t = self.data.time
        if self._contact_pass is not None and self._contact_pass[0] == t:
            return self._contact_pass[1]
        m, d, f = self.model, self.data, self._force6
        left = right = other = table = person = 0.0
        selfc: list[tuple[str, str, float]] = []
        robot, gripper, pads = self._robot_geom, self._gripper_geom, self._pad_side
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            r1, r2 = robot[g1], robot[g2]
            if not (r1 or r2 or g1 == self._bottle_geom or g2 == self._bottle_geom):
                continue
            mujoco.mj_contactForce(m, d, i, f)
            fn = abs(float(f[0]))
            if g1 == self._bottle_geom or g2 == self._bottle_geom:
                g = g2 if g1 == self._bottle_geom else g1
                if pads[g] == 1:
                    left += fn
                elif pads[g] == 2:
                    right += fn
                elif g == self._table_geom:
                    table += fn
                elif robot[g]:
                    other += fn
            elif self._person_geom[g1] or self._person_geom[g2]:
                person += fn
            elif r1 and r2:
                if not (gripper[g1] and gripper[g2]):
                    selfc.append((m.geom(g1).name, m.geom(g2).name, fn))
            elif g1 == self._table_geom or g2 == self._table_geom:
                selfc.append((m.geom(g1).name, m.geom(g2).name, fn))
        result = _ContactPass(Contacts(left, right, other, table), person, tuple(selfc))
        self._contact_pass = (t, result)
        return result

    # ------------------------------------------------------------------ the Vicon view

    def visible_markers(self, cameras: tuple[tuple[float, float, float], ...] = VICON_CAMERAS_M,
                        min_cameras: int = 2) -> int:
        """How many bottle markers at least ``min_cameras`` Vicon cameras see (rays blocked by any other
        visible geometry: the arm, the gripper, the hand)."""
        d, m = self.data, self.model
        geomid = np.zeros(1, dtype=np.int32)
        seen = 0
        for s in self._markers:
            p = d.site_xpos[s]
            if self._under_pad(p, float(m.site_size[s, 0])):
                continue
            n = 0
            for cam in cameras:
                vec = np.asarray(cam) - p
                dist = mujoco.mj_ray(m, d, p, vec, _RAY_GROUPS, 1, self._bottle_body, geomid)
                if dist < 0.0 or dist > 1.0:
                    n += 1
                    if n >= min_cameras:
                        seen += 1
                        break
        return seen

    def _under_pad(self, p: np.ndarray, radius_m: float) -> bool:
        """True when the point ``p`` (a marker of radius ``radius_m``) is inside a pad's box (grown by it)."""
        for g in self._pads:
            local = self.data.geom_xmat[g].reshape(3, 3).T @ (p - self.data.geom_xpos[g])
            if np.all(np.abs(local) <= self.model.geom_size[g] + radius_m):
                return True
        return False

    # ------------------------------------------------------------------ pushes and stepping

    def push(self, push: Push) -> None:
        """Schedule a push (see :class:`Push`)."""
        if push.link not in self._push_bodies:
            raise ValueError(f"unknown push target {push.link!r}; one of {PUSH_TARGETS}")
        self._pushes.append(push)

    def step(self, dt_s: float) -> None:
        """Advance by ``dt_s`` (a multiple of the timestep; rounded): per physics step the pushes due, the
        2F-85's registers, one ``mj_step``."""
        h = self.model.opt.timestep
        for _ in range(max(1, round(dt_s / h))):
            t = self.time_s
            self.data.xfrc_applied[:] = 0.0
            for p in self._pushes:
                if p.t_s <= t < p.t_s + p.duration_s:
                    self.data.xfrc_applied[self._push_bodies[p.link]] += p.wrench
                    if p not in self.pushes_applied:
                        self.pushes_applied.append(p)
            self.gripper.step(self.data, h)
            mujoco.mj_step(self.model, self.data)
