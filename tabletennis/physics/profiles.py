"""Physics profiles: the ball's air and the ball-table contact, as named sets chosen at load time.

A profile holds what differs between two accounts of how a table-tennis ball flies and bounces:
the ball's fluid coefficients (MuJoCo's ellipsoid model) and the ball-table contact pair (both
halves). ``tabletennis.physics.scene.load_model(name, profile=...)`` writes them into the MJCF
spec before it compiles (``mujoco.MjSpec``); everything else (the net, the floor, the paddle, the
arm, the options) is the scene's calibrated MJCF, whatever the profile.

Profiles:

- ``ittf``: the calibration to the rule book and the literature
  (``tests/test_calibration.py``): drag coefficient 0.456, net lift coefficient 0.25 at spin
  ratio 0.5, spin decay; a ball dropped from 0.305 m rises about 0.24 m ("about 23 cm").
  These are also the values written in ``assets/tabletennis/ball.xml`` and
  ``ball_table_contacts.xml`` (a test checks that they agree), so the files compile on their own.
- ``sysid``: the system-identified ball and table of the MuJoCo model that DeepMind's
  competitive table-tennis robot used to simulate the shipped rally balls (notebook
  ``ball_states_viz.ipynb`` of google-deepmind/competitive_robot_table_tennis, code Apache 2.0,
  data CC-BY 4.0, Google LLC): ``fluidcoef="0.235 0.25 0.0 1.0 1.0"``, ball-table pair
  ``solref="-1000000 -17" solimp="0.98 0.99 0.001 0.5 2" friction="0.1 0.1 0.005 0.0001 0.0001"
  solreffriction="-0.0 -200.0"``. Its options (timestep 0.001, implicitfast, elliptic cones,
  density 1.225, viscosity 1.8e-5) and ball (r 0.02, mass 2.7e-3, inertia 7.2e-7) are ours
  already. It says nothing about the net, the floor or the paddle: those keep the ``ittf``
  calibration.

``PhysicsProfile.flight`` gives the matching point-mass flight model (drag, Magnus lift net of
the added-mass term, spin decay; ``tabletennis.physics.flight``), and ``PhysicsProfile.aiming``
what the aiming of a return assumes: for ``sysid`` that flight model and the spin the paddle
gives the ball; for ``ittf`` the drag-only, frictionless mirror law that the packaged library and
every published result were made with (``LEGACY_AIMING``). Measured with the free paddle
(``scripts/compare_physics.py``), the full model changes the ``ittf`` landing error by under
2 cm (median), while under ``sysid`` it halves it (28 -> 13 cm on nospin serves), so that the
landing error no longer depends on the profile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from tabletennis.base.errors import UsageError
from tabletennis.physics.constants import (
    AIR_DENSITY,
    AIR_VISCOSITY,
    BALL_INERTIA,
    BALL_MASS,
    BALL_RADIUS,
)
from tabletennis.physics.flight import PADDLE_GRIP, PADDLE_KEPT, AimingModel, FlightModel

if TYPE_CHECKING:  # only for a type hint: the command line's --physics needs no MuJoCo
    import mujoco

#: The ball geom whose fluid coefficients a profile sets.
BALL_GEOM = "ball"
#: The contact pairs of the ball with the two table halves, which a profile sets.
TABLE_PAIRS = ("ball_table_own", "ball_table_opponent")


@dataclass(frozen=True)
class PhysicsProfile:
    """The ball's air and its contact with the table.

    Attributes:
        name: the profile's name (a key of ``PROFILES``).
        description: one line for the command line's help.
        fluidcoef: the ball's ellipsoid fluid coefficients (blunt drag, slender drag, angular
            drag, Kutta lift, Magnus lift).
        table_solref: ball-table ``solref`` (direct form: -stiffness, -damping).
        table_solimp: ball-table ``solimp``.
        table_friction: ball-table ``friction`` (5 values, condim 3 uses the first two).
        table_solreffriction: ball-table ``solreffriction``.
        source: where the values come from (attribution).
        full_aiming: aim returns with this profile's flight model and the paddle's spin
            (``PADDLE_GRIP``); False: ``LEGACY_AIMING``.
    """

    name: str
    description: str
    fluidcoef: tuple[float, float, float, float, float]
    table_solref: tuple[float, float]
    table_solimp: tuple[float, float, float, float, float]
    table_friction: tuple[float, float, float, float, float]
    table_solreffriction: tuple[float, float]
    source: str = ""
    full_aiming: bool = True

    def apply(self, spec: mujoco.MjSpec) -> None:
        """Write the profile into an MJCF spec (the ball geom and the ball-table pairs it has).

        Scenes without a ball (the arm alone) are left as they are.
        """
        geoms = {g.name: g for g in spec.geoms}
        if BALL_GEOM in geoms:
            geoms[BALL_GEOM].fluid_coefs = list(self.fluidcoef)
        for pair in spec.pairs:
            if pair.name in TABLE_PAIRS:
                pair.solref = list(self.table_solref)
                pair.solimp = list(self.table_solimp)
                pair.friction = list(self.table_friction)
                pair.solreffriction = list(self.table_solreffriction)

    @property
    def flight(self) -> FlightModel:
        """The point-mass flight model of MuJoCo's ellipsoid fluid forces on this ball.

        For a sphere of radius r (MuJoCo's ``mj_viscousForces`` and ``mj_addedMassForces``):
        drag ``-(3 pi D mu + rho |v| C_blunt pi r^2) v`` (D = 2r), lift
        ``rho V (C_magnus - 1/2) (omega x v)`` (the added-mass term of a sphere is
        ``-rho V/2 (omega x v)``; Kutta lift vanishes for a sphere), and the torque
        ``-(pi D^3 mu + rho |omega| C_angular 8/15 pi r^5) omega``.
        """
        blunt, _, angular, _, magnus = self.fluidcoef
        r, m = BALL_RADIUS, BALL_MASS
        volume = 4.0 / 3.0 * math.pi * r**3
        return FlightModel(
            drag=AIR_DENSITY * blunt * math.pi * r**2 / m,
            linear_drag=3.0 * math.pi * 2 * r * AIR_VISCOSITY / m,
            lift=AIR_DENSITY * volume * (magnus - 0.5) / m,
            spin_decay=AIR_DENSITY * angular * 8.0 / 15.0 * math.pi * r**5 / BALL_INERTIA,
            linear_spin_decay=math.pi * (2 * r) ** 3 * AIR_VISCOSITY / BALL_INERTIA,
        )

    @property
    def aiming(self) -> AimingModel:
        """What the aiming of a return assumes under this profile (see the module docstring)."""
        if not self.full_aiming:
            return LEGACY_AIMING
        return AimingModel(self.flight, grip=PADDLE_GRIP, kept=PADDLE_KEPT)


#: The aiming of a return before the profiles: gravity and drag 0.134 / m, no spin, no grip.
LEGACY_AIMING = AimingModel(FlightModel(drag=0.134))

_ATTRIBUTION = (
    "system-identified MuJoCo ball and table of google-deepmind/competitive_robot_table_tennis "
    "(ball_states_viz.ipynb; Apache 2.0 / CC-BY 4.0, Google LLC)"
)

#: The named profiles.
PROFILES: dict[str, PhysicsProfile] = {
    "ittf": PhysicsProfile(
        name="ittf",
        description="calibrated to the ITTF rule book and the literature (test_calibration.py)",
        fluidcoef=(0.228, 0.25, 1.5, 1.0, 0.7),
        table_solref=(-1e6, -55.0),
        table_solimp=(0.9, 0.95, 0.001, 0.5, 2.0),
        table_friction=(0.15, 0.15, 0.005, 0.0001, 0.0001),
        table_solreffriction=(-1e6, -1000.0),
        source="tests/test_calibration.py",
        full_aiming=False,
    ),
    "sysid": PhysicsProfile(
        name="sysid",
        description="the system-identified ball and table of the real rally balls "
        "(DeepMind's competitive table-tennis robot); net, floor, paddle as ittf",
        fluidcoef=(0.235, 0.25, 0.0, 1.0, 1.0),
        table_solref=(-1e6, -17.0),
        table_solimp=(0.98, 0.99, 0.001, 0.5, 2.0),
        table_friction=(0.1, 0.1, 0.005, 0.0001, 0.0001),
        table_solreffriction=(-0.0, -200.0),
        source=_ATTRIBUTION,
    ),
}

#: The profile used when none is named.
DEFAULT_PROFILE = "ittf"
#: The profile of files (libraries, policies, checkpoints) written before profiles existed.
LEGACY_PROFILE = "ittf"


def get_profile(name: str | PhysicsProfile | None = None) -> PhysicsProfile:
    """The profile of that name (``DEFAULT_PROFILE`` for None; a profile is returned as is).

    Raises:
        UsageError: an unknown name.
    """
    if isinstance(name, PhysicsProfile):
        return name
    if name is None:
        name = DEFAULT_PROFILE
    if name not in PROFILES:
        raise UsageError(f"unknown physics profile {name!r}; known: {', '.join(PROFILES)}")
    return PROFILES[name]
