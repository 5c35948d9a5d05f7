"""Rider: pedals toward a target speed within a W'-balance power budget (Skiba 2012).

Equations and symbols: :class:`plant.params.RiderParams`. While the rider pedals
(target speed > 0) the crank is tied to the wheel by the chain, so the crank speed is
the wheel speed divided by the chain ratio and the rider only ever pushes (torque >= 0);
not pedalling, the rider gives no torque and the crank stands on its freewheel (the
step's cadence output is 0).

Besides riding, the rider's state (the tick input ``rider_mode``, legal.md's events):

- :data:`RIDE` (0): seated, pedalling toward the target speed (or not, target <= 0);
- :data:`BACKPEDAL` (1): seated, turning the crank backward on its freewheel: no drive,
  the crank sensor reads ``-backpedal_torque_nm`` (sent as Cadence 0, icd.md 1.1);
- :data:`WALK` (2): walking beside the bike, pushing it (:func:`walk_push_n`); their
  85 kg are off the vehicle (the road's rolling and grade forces and the inertia the
  forces accelerate are the bike's and its cargo's), and the work they do on their own
  body is theirs (:func:`walking_power_w`), so the audit's stored energies stay those of
  the whole mass and close without a jump when the rider gets off or on.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from plant._jax import jnp
from plant.params import RiderParams

RIDE = 0.0
BACKPEDAL = 1.0
WALK = 2.0
MODES = {"ride": RIDE, "backpedal": BACKPEDAL, "walk": WALK}


class RiderEffort(NamedTuple):
    """What the rider does at this instant."""

    crank_torque_nm: Any
    power_w: Any
    w_prime_rate_w: Any  # dW'/dt (J/s)


def effort(
    rp: RiderParams,
    speed_mps: Any,
    target_speed_mps: Any,
    crank_speed_rad_s: Any,
    w_prime_j: Any,
) -> RiderEffort:
    """Crank torque, power and W' rate for the present speed, target and W' balance."""
    demand = jnp.clip(rp.speed_gain_nm_s_per_m * (target_speed_mps - speed_mps),
                      0.0, rp.peak_torque_nm)
    demand = jnp.where(target_speed_mps > 0.0, demand, 0.0)
    reserve = jnp.clip(w_prime_j / rp.w_prime_j, 0.0, 1.0)
    available_w = rp.critical_power_w + (rp.max_power_w - rp.critical_power_w) * reserve
    torque_cap = available_w / jnp.maximum(crank_speed_rad_s, rp.min_crank_speed_rad_s)
    torque = jnp.minimum(demand, torque_cap)
    power = torque * crank_speed_rad_s
    below_cp = rp.critical_power_w - power
    tau_rec = rp.recovery_tau_a_s * jnp.exp(-rp.recovery_tau_rate_per_w * below_cp) \
        + rp.recovery_tau_b_s
    rate = jnp.where(below_cp < 0.0, below_cp, (rp.w_prime_j - w_prime_j) / tau_rec)
    return RiderEffort(crank_torque_nm=torque, power_w=power, w_prime_rate_w=rate)


def walk_push_n(rp: RiderParams, speed_mps: Any) -> Any:
    """The walking rider's push on the bike: 40 N (1 - v / 5 km/h), within +-40 N (above
    10 km/h, or rolling backward, the rider holds or shoves the bike as hard as they can)."""
    return rp.walk_push_n * jnp.clip(1.0 - speed_mps / rp.walk_push_zero_mps, -1.0, 1.0)


def walking_power_w(rp: RiderParams, push_n: Any, speed_mps: Any, accel_mps2: Any,
                    gravity_mps2: Any, sin_theta: Any) -> Any:
    """What the walking rider puts in: the push on the bike and the work on their own body
    (accelerating it and lifting it on a grade), m_r (dv/dt + g sin(theta)) v + F v."""
    return (push_n + rp.mass_kg * (accel_mps2 + gravity_mps2 * sin_theta)) * speed_mps
