"""What the simulator reads of a design: paper units to its own, once (`physical`).

A design is a flat dict of dotted names in the paper's units: the springs "S.K<s>" (N/m),
"S.D<s>" (N s/m), "S.N<s>" (m) per spring s of `model.SPRINGS`, the hip drive "C.A", "C.B" (deg)
and "C.w" (Hz), the friction "mu_stick", "mu_slide", and any of the unknowns "U.<name>"
(`UNKNOWNS`, the string and spring-law keys). `physical` turns it into what the step reads
(springs tiled over both legs, radians, rad/s, the unknowns at their `Geometry` defaults where
the design has none); `hip_targets` and `hip_motion` are Eq. (3)-(4); `pose_lengths`,
`pose_tension` and `standing_tension` the springs at a held pose.
"""
from __future__ import annotations

import functools
import math
from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.sim import forces, model, planar
from biped_opt.sim.compiled import compiled

# The paper's continuous unknowns that are data, not shape (issue 19): a design may carry any of
# them as a key "U.<name>" (batched like S and C, so an identification never recompiles); absent,
# each is the `Geometry` field of the same name. Angles in degrees, as in `Geometry`.
UNKNOWNS = {
    "ground_k": "N, Eq. (5) stiffness k of G_y = k y^3 (1 + b y')",
    "ground_b": "s per velocity unit, Eq. (5) damping b",
    "ground_length_unit": "m, the length that makes Eq. (5)'s y non-dimensional",
    "ground_velocity_unit": "m/s, the unit of Eq. (5)'s y'",
    "stiction_stiffness": "N/m, the tangential anchor spring that realises stiction",
    "stiction_damping": "N s/m, its damper",
    "slide_velocity_unit": "m/s, the unit of x' in Eq. (5)'s sliding law (stiction_law 'velocity')",
    "knee_lo": "deg, knee stop (hyperextension side; 0 = straight)",
    "knee_hi": "deg, knee stop (flexion side)",
    "ankle_lo": "deg, ankle stop (plantarflexion side)",
    "ankle_hi": "deg, ankle stop (dorsiflexion side)",
    "string_ref_hip": "deg, hip angle of the pose at which the strings are cut",
    "string_ref_knee": "deg, knee angle of that pose",
    "string_ref_ankle": "deg, ankle angle of that pose",
    "servo_kp": "N m/rad, the hip servos' position gain (hip_drive 'servo')",
    "servo_kv": "N m s/rad, their velocity gain",
    "servo_torque": "N m, their torque limit",
}
# The servo unknowns reach the step only when a design carries one of them (the others then at
# their `Geometry` values); without them the servos are the MjModel's own constants, so a design
# without servo keys runs the same program as before they existed.
SERVO_KEYS = ("servo_kp", "servo_kv", "servo_torque")
# Per spring (suffix 11, 12, 21, 22): the string's model. "U.string_on<s>" 1 = the spring hangs on
# an inextensible string cut so that the spring is at "U.string_N<s>" (m; default the natural
# length of `Geometry.string_reference`'s preset) at the reference pose, 0 = the spring spans its
# attachment points directly (x = path length, no string).
STRING_KEYS = ("string_on", "string_N")
# "U.spring_law": how Eq. (2) is read. 0 (or absent) = every spring a tension spring (it acts
# while longer than N and never pushes); 1 = as printed (it acts whenever its length x > 0, so a
# spring on no string pushes below N). A design without the key runs the program it always did.
SPRING_LAW = "spring_law"


def unknown_default(geometry: model.Geometry, name: str) -> float:
    """The `Geometry` value of an unknown of UNKNOWNS (ranges split into their two ends)."""
    split = {"knee_lo": ("knee_range", 0), "knee_hi": ("knee_range", 1),
             "ankle_lo": ("ankle_range", 0), "ankle_hi": ("ankle_range", 1)}
    if name in split:
        field, i = split[name]
        return float(getattr(geometry, field)[i])
    return float(getattr(geometry, name))


def _unknown(p, geometry: model.Geometry, name: str):
    return p[f"U.{name}"] if f"U.{name}" in p else unknown_default(geometry, name)


def pose_lengths(geometry: model.Geometry, hip, knee, ankle, dtype=None) -> jax.Array:
    """Path lengths (4,) m of one leg's springs (S11, S12, S21, S22) at joint angles in degrees
    (traceable; the planar closed forms of the simulator's own MjModel)."""
    dtype = dtype or jnp.result_type(float)
    c = compiled(geometry)
    pm, ix = c.planar, c.indices
    qpos = jnp.zeros(pm.nv, dtype)
    for angle, joints in ((hip, ix.hip), (knee, ix.knee), (ankle, ix.ankle)):
        qpos = qpos.at[jnp.array(joints)].set(jnp.deg2rad(jnp.asarray(angle, dtype)))
    return planar.tendons(pm, qpos, jnp.zeros(pm.nv, dtype))[0][jnp.array(ix.tendons[:4])]


def pose_tension(p: Mapping[str, jax.Array], geometry: model.Geometry, hip=0.0, knee=0.0,
                 ankle=0.0) -> jax.Array:
    """Static tension (4,) N of one leg's springs held at a pose (deg, at rest): Eq. (2) on the
    design's springs and strings (`physical`)."""
    q = physical({"mu_stick": 0.0, "mu_slide": 0.0, **p}, geometry)  # friction plays no part
    length = pose_lengths(geometry, hip, knee, ankle, q["K"].dtype)
    printed = q.get("printed")
    return forces.spring_tension(length, 0.0, q["K"][:4], q["D"][:4], q["N"][:4],
                                 q["string"][:4], None if printed is None else printed[:4])


@functools.partial(jax.jit, static_argnums=0)
def _pose_tension_batch(geometry: model.Geometry, batch):
    return jax.vmap(lambda p: pose_tension(p, geometry))(batch)


def standing_tension(geometry: model.Geometry, batch: Mapping[str, np.ndarray]) -> np.ndarray:
    """(B, 4) static tension of each world's springs at the straight standing pose, N
    (`pose_tension` of every design of `batch`; its S., C. and U. keys are read)."""
    keys = [k for k in batch if k.startswith(("S.", "U.", "C."))]
    return np.asarray(_pose_tension_batch(geometry, {k: jnp.asarray(batch[k]) for k in keys}))


def _string_on(p, geometry: model.Geometry, s: str):
    """1 if spring `s` hangs on a string ("U.string_on<s>", default: every spring when the
    geometry cuts strings, none otherwise), else 0."""
    return p.get(f"U.string_on{s}", 1.0 if geometry.string_reference else 0.0)


def strings(p, geometry: model.Geometry, dtype):
    """The strings' lengths (4,) m: `model.string_lengths` (`Compiled.strings`) unless the design
    carries the string unknowns, then the same rule traced (the reference pose's path lengths
    from the planar closed forms of the same MjModel, so a batch of string rules needs one
    compile)."""
    keys = [f"U.{k}" for k in ("string_ref_hip", "string_ref_knee", "string_ref_ankle")]
    keys += [f"U.{k}{s}" for k in STRING_KEYS for s in model.SPRINGS]
    if not any(k in p for k in keys):
        return jnp.asarray(compiled(geometry).strings, dtype)
    length = pose_lengths(geometry, *(_unknown(p, geometry, f"string_ref_{j}")
                                      for j in ("hip", "knee", "ankle")), dtype)
    ref = (model.preset(geometry.string_reference) if geometry.string_reference
           else {f"S.N{s}": 0.0 for s in model.SPRINGS})
    out = []
    for i, s in enumerate(model.SPRINGS):
        on = _string_on(p, geometry, s)
        n_ref = p.get(f"U.string_N{s}", ref[f"S.N{s}"])
        out.append(on * jnp.maximum(length[i] - n_ref + geometry.string_offset[i], 0.0))
    return jnp.stack(out).astype(dtype)


def physical(p: Mapping[str, jax.Array], geometry: model.Geometry) -> dict[str, jax.Array]:
    """Paper units -> simulator units, for one biped: springs tiled over both legs, the
    unknowns (UNKNOWNS, `Geometry` defaults unless the design carries them; the servo's three
    only when the design carries one of them, `SERVO_KEYS`)."""
    K = jnp.stack([p[f"S.K{s}"] for s in model.SPRINGS])
    D = jnp.stack([p[f"S.D{s}"] for s in model.SPRINGS])
    N = jnp.stack([p[f"S.N{s}"] for s in model.SPRINGS])
    st = strings(p, geometry, K.dtype)
    two = lambda a: jnp.concatenate([a, a])
    q = {"K": two(K), "D": two(D), "N": two(N), "string": two(st),
         "A": jnp.deg2rad(p["C.A"]), "B": geometry.hip_offset_sign * jnp.deg2rad(p["C.B"]),
         "omega": 2 * math.pi * p["C.w"],
         "mu_stick": p["mu_stick"], "mu_slide": p["mu_slide"]}
    if f"U.{SPRING_LAW}" in p:  # Eq. (2) as printed for the springs on no string (`forces`)
        off = [1.0 - _string_on(p, geometry, s) for s in model.SPRINGS]
        q["printed"] = two(p[f"U.{SPRING_LAW}"] * jnp.stack(off).astype(K.dtype))
    servo = any(f"U.{n}" in p for n in SERVO_KEYS)
    for name in UNKNOWNS:
        if name.startswith("string_ref") or (name in SERVO_KEYS and not servo):
            continue
        v = _unknown(p, geometry, name)
        if name in ("knee_lo", "knee_hi", "ankle_lo", "ankle_hi"):
            v = jnp.deg2rad(v) if f"U.{name}" in p else math.radians(v)
        q[name] = v
    return q


def hip_targets(t, A, B, omega):
    """Eq. (3) and (4): right P_r = A sin(wt) + B, left P_l = A sin(wt + pi) + B."""
    return jnp.stack([A * jnp.sin(omega * t) + B, A * jnp.sin(omega * t + math.pi) + B])


def hip_motion(t, A, B, omega):
    """Eq. (3) and (4) with their time derivatives, (right, left) each.

    Returns:
      angle (2,) rad (exactly `hip_targets`), rate (2,) rad/s, acceleration (2,) rad/s^2.
    """
    phase = jnp.stack([omega * t, omega * t + math.pi])
    s, c = jnp.sin(phase), jnp.cos(phase)
    return A * s + B, A * omega * c, -A * omega * omega * s
