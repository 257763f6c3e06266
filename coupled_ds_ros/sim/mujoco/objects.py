"""The objects the person hands over: bottles of many sizes, masses and surfaces.

A :class:`BottleSpec` is a rigid cylinder whose frame O (the Vicon object frame, the one ``target_node`` tracks)
is on its axis at mid height, z_O along the axis toward the cap. Its centre of mass is on the axis at
``com_height_fraction`` of the height above the bottom (0.5: full or empty; a half-full bottle of water has it
lower). ``friction`` is the sliding friction of its surface against the pads and the table: MuJoCo takes the
larger of two geoms' coefficients, so the bottle's geom is given priority and its own coefficient is used for
every contact it makes.

:func:`random_bottle` draws within the 2F-85's reach (stroke 85 mm, 20–235 N per pad): Ø 50–80 mm,
150–250 mm tall, 0.2–1.0 kg, friction 0.3–1.0, a quarter of them half full.

Units: m, kg; frames as in :mod:`.world`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

#: Ranges :func:`random_bottle` draws from (m, m, kg, –).
DIAMETER_RANGE_M = (0.050, 0.080)
HEIGHT_RANGE_M = (0.150, 0.250)
MASS_RANGE_KG = (0.2, 1.0)
FRICTION_RANGE = (0.3, 1.0)
#: The centre of mass of a half-full bottle, as a fraction of the height above its bottom.
HALF_FULL_COM_FRACTION = 0.3
HALF_FULL_PROBABILITY = 0.25


@dataclass(frozen=True)
class BottleSpec:
    """One bottle (see the module docstring); the default is the 0.5 kg Ø 65 × 200 mm bottle of the tests."""

    diameter_m: float = 0.065
    height_m: float = 0.2
    mass_kg: float = 0.5
    friction: float = 0.5
    com_height_fraction: float = 0.5

    def __post_init__(self) -> None:
        checks = {
            "diameter_m": 0.0 < self.diameter_m < 0.085,  # it must fit between the open pads
            "height_m": 0.05 <= self.height_m <= 0.5,
            "mass_kg": 0.0 < self.mass_kg <= 5.0,
            "friction": 0.0 < self.friction <= 2.0,
            "com_height_fraction": 0.05 <= self.com_height_fraction <= 0.95,
        }
        bad = [f"{k}={getattr(self, k)}" for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"bottle out of range: {', '.join(bad)} (diameter < 85 mm, height 0.05–0.5 m, mass "
                             "≤ 5 kg, friction ≤ 2, centre of mass 5–95 % of the height)")

    @property
    def radius_m(self) -> float:
        return self.diameter_m / 2.0

    @property
    def com_in_o_m(self) -> float:
        """The centre of mass along z_O from O (m): negative when it is below mid height."""
        return (self.com_height_fraction - 0.5) * self.height_m

    @property
    def rest_z_m(self) -> float:
        """Height of O above the table when the bottle stands upright (m)."""
        return self.height_m / 2.0

    def describe(self) -> dict[str, Any]:
        return {k: round(v, 4) for k, v in asdict(self).items()}


def random_bottle(rng: np.random.Generator) -> BottleSpec:
    """A bottle drawn from the ranges above (uniform; a quarter half full)."""
    d = float(rng.uniform(*DIAMETER_RANGE_M))
    h = float(rng.uniform(*HEIGHT_RANGE_M))
    m = float(rng.uniform(*MASS_RANGE_KG))
    mu = float(rng.uniform(*FRICTION_RANGE))
    com = HALF_FULL_COM_FRACTION if rng.uniform() < HALF_FULL_PROBABILITY else 0.5
    return BottleSpec(diameter_m=d, height_m=h, mass_kg=m, friction=mu, com_height_fraction=com)


#: Where the Menagerie 2F-85's pad centre is along tool0's z (m) for a gap between the pads (m), measured
#: (docs/physics_models.md, "The TCP"): the pads swing on their four-bar linkage as they close.
PAD_CENTRE_BY_GAP_M: tuple[tuple[float, float], ...] = ((0.0, 0.1546), (0.054, 0.1507), (0.065, 0.1482),
                                                        (0.085, 0.1416))
#: How far beyond the pad centre (toward the fingertips, m) the bottle's axis is put: a contact behind the pad
#: centre makes the adaptive 2F-85 turn its fingertips in and pull the bottle into the palm (docs/physics_models.md);
#: 8 mm covers the close gate's 5 mm tolerance and the Vicon object model's origin error (up to 3 mm per axis).
GRASP_DEPTH_MARGIN_M = 0.008


def side_grasp_offset_xyz_m(bottle: BottleSpec, tcp_z_m: float) -> tuple[float, float, float]:
    """target_node's ``grasp_offset_xyz`` for the default side grasp (approach along +x_O) of ``bottle`` with
    the TCP ``tcp_z_m`` along tool0's z: the bottle's axis where the pads' centre is once they have closed on
    its diameter, plus :data:`GRASP_DEPTH_MARGIN_M` toward the fingertips, as a user sets the grasp for the
    object's size. Position of the grasp frame G in O, m (G on the x_O axis, before or beyond the axis)."""
    gaps, depths = zip(*PAD_CENTRE_BY_GAP_M, strict=True)
    axis_z_m = float(np.interp(bottle.diameter_m, gaps, depths)) + GRASP_DEPTH_MARGIN_M
    return (tcp_z_m - axis_z_m, 0.0, 0.0)  # G sits (axis − TCP) before O along the approach +x_O
