"""The grasp in contact physics (MuJoCo): scene, physics world, carried bottle, pushes, outcome, trials.

- :mod:`.menagerie`: MuJoCo Menagerie's UR5e + Robotiq 2F-85 (pinned wheel, nothing downloaded) behind the UR
  velocity interface (docs/physics_models.md).
- :mod:`.scene`: that robot with the bottle, the person's hand and the cameras; :mod:`.objects`: the bottles.
- :mod:`.robotiq_registers`: the 2F-85 registers (POS, SPE, FOR, GTO → OBJ) on the Menagerie 2F-85's actuator.
- :mod:`.world`: :class:`~.world.PhysicsWorld`, the UR5e behind a velocity/position interface, the
  2F-85, the bottle, the person's hand, pushes, the Vicon view of the bottle.
- :mod:`.carry`: the hand's path (pick up, carry, put down or hold out, let go).
- :mod:`.outcome`: the success criterion and the failure classes.
- :mod:`.trial`: randomised trials and the lock-step runner (no DDS, simulated clock).
- :mod:`.render`: an offscreen frame strip / GIF of a trial.

Frames: the MuJoCo world is the robot's ``base_link`` (REP-103, z up); the table top is the plane
z = 0; positions in m, quaternions scalar-first ``[w, x, y, z]`` (MuJoCo's own order too).
"""
