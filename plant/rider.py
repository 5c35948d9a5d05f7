"""Rider: pedals toward a target speed within a W'-balance power budget (Skiba 2012).

Equations and symbols: :class:`plant.params.RiderParams`. While the rider pedals
(target speed > 0) the crank is tied to the wheel by the chain, so the crank speed is
the wheel speed divided by the chain ratio and the rider only ever pushes (torque >= 0);
not pedalling, the rider gives no torque and the crank stands on its freewheel (the
step's cadence output is 0).
"""

from __future__ import annotations

from typing import Any, NamedTuple

from plant._jax import jnp
from plant.params import RiderParams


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
