"""The multi-collision brake of production cars: after a first impact (the airbag's trigger)
it brakes at about 6 m/s² down to 10 km/h and does not steer. The industry's baseline. With
wheel brakes (DESIGN §3.10) it brakes through ESC, as production cars do: the deceleration
shared by the four wheels, and a yaw moment from braking one side harder that stops a spin
(the driver's intent, with no steering, is straight on: a yaw rate of nought)."""

from __future__ import annotations

from numba import njit

from postcrash import models
from postcrash.control import esc
from postcrash.control import layout as L
from postcrash.vehicle import K_D, G, M

DECEL, UNTIL = L.BLOCK, L.BLOCK + 1  # m/s², m/s

DECEL_MPS2 = 6.0
UNTIL_MPS = 10.0 / 3.6


def block(c, decel_mps2: float, until_mps: float) -> None:
    c[DECEL], c[UNTIL] = decel_mps2, until_mps


@njit(cache=True, forceinline=True)
def update(c, cs, vx, wz, p):
    """The force on each axle: the deceleration with the drag made up for (two driven axles),
    then, at the end speed, the force that holds it."""
    hold = 0.5 * p[K_D] * vx * vx
    if c[L.ROLLING] != 0.0:
        hold -= 0.5 * models.rolling_resistance(max(vx, 0.0), p[M] * p[G], p)
    if c[L.WHEEL_BRAKES] != 0.0:
        cs[L.F_U] = hold
        braking = vx > c[UNTIL]
        esc.brakes(cs, c[DECEL] if braking else 0.0, esc.moment(wz, 0.0, p) if braking else 0.0,
                   p)
        return
    cs[L.F_U] = hold - 0.5 * p[M] * c[DECEL] if vx > c[UNTIL] else hold
