"""Explicit forces of the biped, for one biped, in JAX: springs (Eq. 2), ground (Eq. 5), stops.

Everything here is a pure function of the current state, computed each step and handed to MJX as
`qfrc_applied`, so MuJoCo's collision and constraint stages never run (docs/model.md, "Why
explicit forces").
"""
from __future__ import annotations

import jax.numpy as jnp


def spring_tension(length, velocity, K, D, N, string, printed=None):
    """Eq. (2): tension of a spring in series with an inextensible string.

    The spring's own length is x = path length - string. It pulls with K (x - N) + D dx/dt while
    longer than N and never pushes: slack (x <= N) gives exactly zero, and damping cannot turn a
    taut spring into a pushing one (the tension is clipped at zero). Eq. (2) writes the damping
    as "- D x'" for the force on the segment; as tension it adds.

    `printed` (8,) 1 where a spring follows Eq. (2) as printed instead: K (x - N) + D dx/dt
    whenever x > 0, so below N it pushes (a negative tension). The simulator sets it only for
    springs on no string (a string cannot push).

    Args:
      length, velocity: (8,) tendon path length (m) and its rate (m/s).
      K, D, N, string: (8,) N/m, N s/m, m, m.
      printed: None (every spring a tension spring) or (8,) 0/1.
    Returns:
      (8,) tension in N, >= 0 where not `printed`.
    """
    x = length - string
    stretch = x - N
    taut = stretch > 0
    t = K * stretch + D * velocity
    tension = jnp.where(taut, jnp.maximum(t, 0.0), 0.0)
    if printed is None:
        return tension
    return jnp.where(printed > 0, jnp.where(x > 0, t, 0.0), tension)


def ground_normal(depth, depth_rate, k, b, length_unit, velocity_unit):
    """Eq. (5), vertical: G_y = k y^3 (1 + b y'), y = depth / length_unit (0 above ground).

    The paper writes G_y = -2.5e5 y^3 (1 - 3.3 y') with y the (negative) height of the contact
    point; here depth = -height > 0 inside the ground, so the signs flip and G_y > 0 pushes up.
    The force never pulls (clipped at zero when the point leaves the ground fast).

    Args:
      depth: (...,) penetration in m (negative above the ground).
      depth_rate: (...,) d depth / dt in m/s (> 0 going in).
    Returns:
      (...,) vertical force in N, >= 0.
    """
    y = jnp.maximum(depth, 0.0) / length_unit
    g = k * y**3 * (1.0 + b * depth_rate / velocity_unit)
    return jnp.maximum(g, 0.0)


def ground_tangential(x, vx, anchor, gy, mu_stick, mu_slide, k_t, c_t):
    """Eq. (5), horizontal: stiction as an anchored spring-damper, sliding as Coulomb friction.

    The paper switches between a "force required to prevent sliding" (stiction) and sliding
    friction. Under explicit integration the force that prevents sliding is realised as a stiff
    spring-damper between the contact point and an anchor set where contact began. While its
    force stays within mu_stick * G_y the point sticks; beyond that it slides with force
    mu_slide * G_y opposing the trial force, and the anchor is dragged along so that the spring
    holds exactly that force (so sticking resumes smoothly once the demand drops below
    mu_stick * G_y). Out of contact the anchor follows the point.

    Args:
      x, vx: (c,) horizontal position (m) and velocity (m/s) of the contact points.
      anchor: (c,) anchor positions, m.
      gy: (c,) vertical ground force, N.
    Returns:
      fx (c,) N, new anchor (c,), sliding (c,) bool.
    """
    trial = -k_t * (x - anchor) - c_t * vx
    limit = mu_stick * gy
    sliding = jnp.abs(trial) > limit
    slide_force = jnp.sign(trial) * mu_slide * gy
    fx = jnp.where(sliding, slide_force, trial)
    in_contact = gy > 0
    # Spring holds fx (damping part ignored at re-anchoring): x - anchor = -fx / k_t.
    new_anchor = jnp.where(sliding, x + slide_force / k_t, anchor)
    new_anchor = jnp.where(in_contact, new_anchor, x)
    fx = jnp.where(in_contact, fx, 0.0)
    return fx, new_anchor, sliding & in_contact


def ground_tangential_velocity(x, vx, anchor, gy, mu_stick, mu_slide, k_t, c_t, v_unit):
    """Eq. (5), horizontal, read literally: the switch is on the foot's velocity.

    G_x = mu_slide x' G_y while mu_slide |x'| G_y > mu_stick G_y (x' = vx / v_unit), else the
    force required to prevent sliding, realised as the anchored spring-damper of
    `ground_tangential` with no force cap. The sliding force opposes the motion; while sliding
    the anchor follows the point, so sticking resumes from zero spring force.

    Args: as `ground_tangential`, plus v_unit (m/s), the unit of x'.
    Returns:
      fx (c,) N, new anchor (c,), sliding (c,) bool.
    """
    rate = vx / v_unit
    sliding = mu_slide * jnp.abs(rate) > mu_stick
    stick = -k_t * (x - anchor) - c_t * vx
    fx = jnp.where(sliding, -mu_slide * rate * gy, stick)
    in_contact = gy > 0
    new_anchor = jnp.where(sliding | ~in_contact, x, anchor)
    fx = jnp.where(in_contact, fx, 0.0)
    return fx, new_anchor, sliding & in_contact


def joint_stop_torque(q, qd, lo, hi, k, c):
    """Penalty torque of a joint stop: a stiff spring-damper beyond [lo, hi], zero inside.

    The damping only resists motion further into the stop (it never pulls the joint in).
    """
    below = q < lo
    above = q > hi
    t_lo = jnp.where(below, k * (lo - q) - c * jnp.minimum(qd, 0.0), 0.0)
    t_hi = jnp.where(above, k * (hi - q) - c * jnp.maximum(qd, 0.0), 0.0)
    return t_lo + t_hi


# Velocity derivatives of the forces above (the damping each adds while active), for the
# implicit-in-damping integrator (`simulator.SimConfig.integrator = "implicit"`): a force
# f(q, v) along a direction with Jacobian J contributes d f / d v = -J^T diag(c) J, and the
# step solves (M + dt C) a = f.


def spring_damping(length, velocity, K, D, N, string, printed=None):
    """d tension / d length rate of `spring_tension`: D while taut and pulling (or, `printed`,
    while x > 0), else 0."""
    x = length - string
    stretch = x - N
    t = K * stretch + D * velocity
    c = jnp.where((stretch > 0) & (t > 0), D, 0.0)
    if printed is None:
        return c
    return jnp.where(printed > 0, jnp.where(x > 0, D, 0.0), c)


def ground_normal_damping(depth, depth_rate, k, b, length_unit, velocity_unit):
    """d G_y / d depth_rate of `ground_normal`: k y^3 b / velocity_unit while it pushes."""
    y = jnp.maximum(depth, 0.0) / length_unit
    g = k * y**3 * (1.0 + b * depth_rate / velocity_unit)
    return jnp.where(g > 0, k * y**3 * b / velocity_unit, 0.0)


def ground_tangential_damping(sticking, c_t):
    """-d fx / d vx of `ground_tangential`: the anchor damping c_t while a point sticks (the
    sliding force mu G_y does not depend on vx)."""
    return jnp.where(sticking, c_t, 0.0)


def joint_stop_damping(q, qd, lo, hi, c):
    """-d torque / d qd of `joint_stop_torque`: c while moving further into a stop, else 0."""
    return jnp.where(((q < lo) & (qd < 0)) | ((q > hi) & (qd > 0)), c, 0.0)
