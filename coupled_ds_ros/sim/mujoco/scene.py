"""The grasp scene: Menagerie's UR5e and 2F-85 (:mod:`.menagerie`), a bottle, the person's hand, cameras.

World frame = the robot's ``base_link`` (REP-103: x forward, z up), m. The table top is the plane z = 0
(the robot stands on it); quaternions scalar-first ``[w, x, y, z]`` (MuJoCo's order too).

- **Robot**: :func:`.menagerie.build_spec` (the UR velocity interface, Menagerie's 2F-85 linkage, self-collision
  with the pairs that touch by construction excluded; docs/physics_models.md).
- **Bottle** (:class:`~.objects.BottleSpec`): a free cylinder whose frame O is on its axis at mid height, with its
  mass and centre of mass, a cap (visual), four Vicon marker sites (two on the cap rim, two on the sides above the
  grasp). Its geom has priority over the pads' and the table's, so its own friction (and the pads' stiffness,
  :data:`BOTTLE_SOLREF`) sets every contact it makes.
- **The person's hand and forearm**: a mocap body holding the bottle's upper part from the far side (+x_O), the
  forearm going away and up. Both collide with the robot (a robot that touches the person feels it and the trial
  sees the force), not with the bottle they hold (a weld, ``hand_grip``, carries it while the hand holds) nor the
  table.

Contact bits: robot geoms are Menagerie's collision geoms (contype = conaffinity = 1); the bottle, the table and
the person use the same bits, and the pairs that must not collide are ``<exclude>``s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from coupled_ds_ros.sim.mujoco.menagerie import SERVO_KP, SERVO_KV, ArmModelConfig, build_spec
from coupled_ds_ros.sim.mujoco.objects import BottleSpec

#: 2F-85 limits (Robotiq 2F-85 datasheet): stroke 85 mm, closing speed 20–150 mm/s, grip force 20–235 N.
STROKE_M = 0.085
SPEED_RANGE_M_S = (0.020, 0.150)
FORCE_RANGE_N = (20.0, 235.0)

BOTTLE_BODY = "bottle"
BOTTLE_GEOM = "bottle"
HAND_BODY = "hand"
#: The person's geoms (they collide with the robot).
PERSON_GEOMS = ("hand_palm", "hand_forearm")
#: The bottle's contact parameters. Having priority, it sets them for every contact it makes (MuJoCo: the geom of
#: higher priority sets friction, solref and solimp), so they are Menagerie's 2F-85 pads': a stiff contact (time
#: constant 4 ms) that a 235 N grip presses in by under a millimetre, not MuJoCo's default (20 ms, ~1 cm).
BOTTLE_SOLREF = (0.004, 1.0)
BOTTLE_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
#: Marker radius (m): 14 mm Vicon markers.
MARKER_RADIUS_M = 0.007


def marker_positions_o(bottle: BottleSpec) -> tuple[tuple[float, float, float], ...]:
    """The four Vicon markers in the bottle frame O (m): two on the cap rim, two on the sides at ±y_O at 30 % of
    the height above O, clear of the pads of the side grasp (a marker under a pad is hidden)."""
    r, h = bottle.radius_m, bottle.height_m
    return ((0.6 * r, 0.0, h / 2), (-0.6 * r, 0.0, h / 2), (0.0, r + MARKER_RADIUS_M, 0.3 * h),
            (0.0, -(r + MARKER_RADIUS_M), 0.3 * h))


@dataclass(frozen=True)
class SceneConfig:
    """What the scene is built with; units in the names. ``servo_kp`` / ``servo_kv`` per UR joint (N m/rad,
    N m s/rad). ``hand_weld_solref``: the hand's grip on the bottle (MuJoCo solref: time constant s, damping)."""

    timestep_s: float = 0.001
    servo_kp: tuple[float, ...] = SERVO_KP
    servo_kv: tuple[float, ...] = SERVO_KV
    bottle: BottleSpec = field(default_factory=BottleSpec)
    bottle_start_xyz_m: tuple[float, float, float] = (0.7, 0.0, 0.1)
    table_friction: float = 0.5
    hand_weld_solref: tuple[float, float] = (0.005, 1.0)
    extra_cameras: bool = True

    def __post_init__(self) -> None:
        if len(self.servo_kp) != 6 or len(self.servo_kv) != 6:
            raise ValueError("servo_kp and servo_kv need 6 values (UR joint order)")

    @property
    def markers_o(self) -> tuple[tuple[float, float, float], ...]:
        return marker_positions_o(self.bottle)


def build_scene_spec(cfg: SceneConfig | None = None):  # -> mujoco.MjSpec
    """The whole scene as an uncompiled ``mujoco.MjSpec`` (see the module docstring)."""
    import mujoco

    cfg = cfg or SceneConfig()
    spec = build_spec(ArmModelConfig(timestep_s=cfg.timestep_s, servo_kp=cfg.servo_kp, servo_kv=cfg.servo_kv,
                                     table_friction=cfg.table_friction))
    spec.modelname = "ur5e_2f85_bottle"
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    spec.visual.quality.shadowsize = 2048
    world = spec.worldbody
    world.add_light(pos=[0.5, -0.5, 2.0], dir=[-0.2, 0.2, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    table = spec.geom("table")
    table.rgba = [0.55, 0.45, 0.35, 1.0]
    if cfg.extra_cameras:
        world.add_camera(name="overview", pos=[1.35, -0.95, 0.75], xyaxes=[0.7, 0.71, 0.0, -0.3, 0.3, 0.9])
        world.add_camera(name="side", pos=[0.45, -1.25, 0.35], xyaxes=[1.0, 0.0, 0.0, 0.0, 0.15, 0.99])

    b = cfg.bottle
    r, h = b.radius_m, b.height_m
    bottle = world.add_body(name=BOTTLE_BODY, pos=list(cfg.bottle_start_xyz_m))
    bottle.add_freejoint(name="bottle_free")
    # A cylinder's inertia about its centre of mass; the mass sits on the axis at com_in_o_m.
    ixx = b.mass_kg * (3.0 * r * r + h * h) / 12.0
    izz = 0.5 * b.mass_kg * r * r
    bottle.explicitinertial = True
    bottle.mass = b.mass_kg
    bottle.ipos = [0.0, 0.0, b.com_in_o_m]
    bottle.inertia = [ixx, ixx, izz]
    bottle.add_geom(name=BOTTLE_GEOM, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, h / 2.0, 0.0], contype=1,
                    conaffinity=1, condim=4, priority=2, friction=[b.friction, 0.005, 0.0001],
                    solref=list(BOTTLE_SOLREF), solimp=list(BOTTLE_SOLIMP),
                    rgba=[0.2, 0.55, 0.9, 0.9], group=1, mass=0.0)
    bottle.add_geom(name="bottle_cap", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.014, 0.008, 0.0],
                    pos=[0.0, 0.0, h / 2.0 + 0.008], contype=0, conaffinity=0, rgba=[0.95, 0.95, 0.95, 1.0],
                    group=1, mass=0.0)
    for k, m in enumerate(marker_positions_o(b)):
        bottle.add_site(name=f"marker_{k}", pos=list(m), size=[MARKER_RADIUS_M, 0.0, 0.0],
                        rgba=[0.9, 0.9, 0.9, 1.0])

    # The hand holds the upper part from the far side: palm at the side +x_O, its centre 30 % of the height above O
    # (above the pads of the side grasp at O), the forearm going away (+x) and up.
    hand = world.add_body(name=HAND_BODY, mocap=True, pos=list(cfg.bottle_start_xyz_m))
    z_palm = 0.3 * h
    skin = [0.93, 0.75, 0.62, 1.0]
    hand.add_geom(name=PERSON_GEOMS[0], type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.012, 0.04, 0.03],
                  pos=[r + 0.013, 0.0, z_palm], contype=1, conaffinity=1, rgba=skin, group=1)
    hand.add_geom(name=PERSON_GEOMS[1], type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.03, 0.0, 0.0],
                  fromto=[r + 0.06, 0.0, z_palm, r + 0.32, 0.0, z_palm + 0.1], contype=1, conaffinity=1,
                  rgba=skin, group=1)
    spec.add_exclude(bodyname1=HAND_BODY, bodyname2=BOTTLE_BODY)
    spec.add_exclude(bodyname1=HAND_BODY, bodyname2="world")
    spec.add_equality(name="hand_grip", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                      name1=HAND_BODY, name2=BOTTLE_BODY, solref=list(cfg.hand_weld_solref),
                      data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0])  # anchor, relpose (identity), torquescale
    return spec


def build_model(cfg: SceneConfig | None = None):  # -> mujoco.MjModel
    """Compile the scene (``mujoco.MjModel``)."""
    return build_scene_spec(cfg).compile()


def rest_height_m(cfg: SceneConfig) -> float:
    """Height of the bottle frame O above the table when the bottle stands upright (m)."""
    return cfg.bottle.rest_z_m
