"""Coordinate order, corner order and sign conventions, defined once.

See ``docs/paper.md`` (the errata). Every module imports these names;
none re-types an index.

Generalised coordinates ``X`` (shape ``(7,)``), in this order everywhere:

=====  ==========  ====  =========================================
index  name        unit  meaning
=====  ==========  ====  =========================================
0      heave       m     chassis centre of gravity, up positive
1      roll        rad   rotation about the forward axis, left side up positive
2      pitch       rad   rotation about the left axis, nose down positive
3..6   wheel_*     m     wheel vertical displacement, up positive, FL RL FR RR
=====  ==========  ====  =========================================

Corner signals (shape ``(4,)``) are always ordered FL, RL, FR, RR.

Signs:

* suspension extension ``d_i = z_i - x_wheel_i`` where the body corner height
  is ``z_i = heave + y_i * roll + p_i * pitch``; positive = extended;
* tyre deflection ``delta_i = q_i - x_wheel_i`` (``q_i`` road height under the
  wheel); positive = compressed, dynamic tyre load = ``k_t * delta_i``;
* damper force ``u_i`` positive pushes the body up and the wheel down
  (``B = T'``); the damper delivers power ``u_i * d_dot_i`` to the car, so a
  dissipative (passive) force satisfies ``u_i * d_dot_i <= 0``.
"""

from __future__ import annotations

from enum import IntEnum

CORNERS: tuple[str, ...] = ("FL", "RL", "FR", "RR")
COORDS: tuple[str, ...] = ("heave", "roll", "pitch", "wheel_FL", "wheel_RL", "wheel_FR", "wheel_RR")
N_COORDS = len(COORDS)
N_CORNERS = len(CORNERS)


class Corner(IntEnum):
    """Corner index into every ``(4,)`` corner array."""

    FL = 0
    RL = 1
    FR = 2
    RR = 3


class Coord(IntEnum):
    """Index into the generalised coordinates ``X``."""

    HEAVE = 0
    ROLL = 1
    PITCH = 2
    WHEEL_FL = 3
    WHEEL_RL = 4
    WHEEL_FR = 5
    WHEEL_RR = 6


BODY_COORDS = slice(0, 3)
"""Slice of ``X`` holding the chassis coordinates (heave, roll, pitch)."""
WHEEL_COORDS = slice(3, 7)
"""Slice of ``X`` holding the four wheel displacements, corner order."""

IS_FRONT: tuple[bool, ...] = (True, False, True, False)
IS_LEFT: tuple[bool, ...] = (True, True, False, False)


class FreeQpos(IntEnum):
    """Offset of each part of a MuJoCo free joint's ``qpos`` (position, then quaternion w x y z)."""

    X = 0
    Y = 1
    Z = 2
    QW = 3
    QX = 4
    QY = 5
    QZ = 6


STATE_POSITIONS = slice(0, N_COORDS)
"""Slice of a first-order state ``s = [X; X']`` (shape ``(14,)``) holding ``X``."""
STATE_RATES = slice(N_COORDS, 2 * N_COORDS)
"""Slice of ``s = [X; X']`` holding ``X'``."""
