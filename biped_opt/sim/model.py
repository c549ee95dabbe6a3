"""The Iida-Rummel-Seyfarth biped as a MuJoCo model, generated from the paper's parameters.

The model is planar: the body (trunk) slides in x (forward) and z (up; the paper's y) and never
rotates (the paper's boom). Each leg is a chain thigh -> shank -> foot with a servo hip and passive
knee and ankle hinges. The eight tension springs are spatial tendons through sites; their forces
(Eq. 2), the ground (Eq. 5), the joint stops and the servos' torque limit are all computed
explicitly in JAX by `biped_opt.sim.forces`, so the generated model has MuJoCo's contact and constraint
stages switched off. `build_xml(geometry, native=True)` instead writes a model with MuJoCo's own
floor contacts, tendon springs and joint limits, for MuJoCo's viewer and the C-engine benchmark.

Joint sign conventions (all angles in radians inside the simulator):
  hip   > 0: thigh swings forward (flexion); the servo target is P(t) = A sin(wt) + B (Eq. 3, 4).
  knee  > 0: knee flexes (shank swings backward relative to the thigh); 0 is a straight leg.
  ankle > 0: dorsiflexion (toe up); 0 is the foot flat when the shank is vertical.

Every reading of the paper's ambiguous geometry is a field of `Geometry` and is argued in
docs/model.md.
"""
from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from biped_opt.params import preset
# The legs (right Eq. 3, left Eq. 4), the springs in Eq. (1)'s column order and their muscles,
# the contact points of a foot.
from biped_opt.vocabulary import CONTACTS, LEGS, MUSCLES, SPRINGS  # noqa: F401


@dataclasses.dataclass(frozen=True)
class Geometry:
    """Static geometry, masses, servo, stops and ground constants (hashable; fixes the model).

    Lengths in metres, masses in kg. Defaults are the appendix L and W vectors under the reading in
    docs/model.md: l9 is the thigh (Table I's l8 label is read as a typo), l4..l6 split the shank.
    """

    # Segments (appendix L).
    foot_front: float = 0.040  # l1: ankle -> toe contact, horizontal
    ankle_height: float = 0.020  # l2: ankle axis above the sole
    heel: float = 0.020  # l3: ankle -> heel contact, horizontal
    shank_upper: float = 0.033  # l4: knee -> upper spring attachment
    shank_mid: float = 0.033  # l5
    shank_lower: float = 0.033  # l6: lower spring attachment -> ankle
    attach_offset: float = 0.020  # l7: attachment points' offset from the shank/thigh axis
    gastro_origin: float = 0.030  # l8: gastrocnemius origin above the knee, on the thigh
    thigh: float = 0.100  # l9: hip -> knee
    # l10, l11: hip->shank spring origins in front of / behind the hip axis: the appendix's 0.040
    # (Table I's "spring attach. 0.02 m" gives no run; docs/calibration.md, C2).
    hip_front: float = 0.040
    hip_back: float = 0.040
    # Masses (appendix W): w1..w3 are both legs' thighs, shanks and feet together, w4 the body,
    # so that W sums to the 0.95 kg of Table I.
    mass_thighs: float = 0.15
    mass_shanks: float = 0.15
    mass_feet: float = 0.15
    mass_body: float = 0.50
    # Springs are steel springs in series with an inextensible string; the string length of each
    # spring is set so that at the reference pose (string_ref_*: hip, knee, ankle) the spring sits at the
    # natural length of the reference preset (docs/model.md, "Strings"). None = no string.
    string_reference: str | None = "run"  # docs/calibration.md, C4
    # Reference pose at which the strings are cut (degrees; signs as the joints, see top).
    # Calibrated to a slightly crouched pose (docs/calibration.md, C3).
    string_ref_hip: float = 10.0
    string_ref_knee: float = 20.0
    string_ref_ankle: float = 10.0
    # Where each string is tied (m; order S11, S12, S21, S22, the same on both legs): moving a
    # tie point along the spring's line of action lengthens the string by d, so d < 0 pre-tensions
    # the spring at the reference pose. Calibrated by CMA-ES with both presets scored together
    # (docs/calibration.md, R6; zeros give reading R3).
    string_offset: tuple[float, float, float, float] = (-0.0045, -0.0020, 0.0030, -0.0080)
    # Sign of the paper's offset B: +1 reads B > 0 as hip flexion (thigh forward), -1 as extension.
    hip_offset_sign: float = 1.0
    # Initial posture of both legs' knees and ankles (degrees); hips start at P(0).
    init_knee: float = 20.0  # docs/calibration.md, C3
    init_ankle: float = 0.0
    # Hip servo (Conrad/Hitec HS-9454 class, see docs/model.md): PD position servo.
    # Calibrated stiff (docs/calibration.md, C1): the paper's simulation prescribes the hip angles.
    servo_kp: float = 100.0  # N m / rad
    servo_kv: float = 0.5  # N m s / rad
    servo_torque: float = 10.0  # N m, torque limit
    # How the hips follow Eq. (3)-(4): "servo" (the PD position servo above tracks P(t)) or
    # "prescribed" (the hip angle, rate and acceleration are P(t) and its derivatives exactly, as
    # SimMechanics drives a joint by motion; the servo's gains are unused and the torque that
    # realises the motion is solved for and reported; `simulator`).
    hip_drive: str = "servo"
    hip_armature: float = 2e-4  # kg m^2, reflected rotor inertia of the servo gearbox
    joint_armature: float = 1e-6  # kg m^2, knee and ankle (numerical regularisation only)
    # Joint stops (penalty torques, active only beyond the range).
    knee_range: tuple[float, float] = (0.0, 150.0)  # degrees
    ankle_range: tuple[float, float] = (-60.0, 60.0)  # degrees
    # Stops are stiff springs scaled to each joint's inertia so that explicit integration at the
    # default time step stays stable (docs/model.md, "Passive joints and stops").
    knee_stop_stiffness: float = 50.0  # N m / rad
    knee_stop_damping: float = 0.1  # N m s / rad
    ankle_stop_stiffness: float = 2.0  # N m / rad
    ankle_stop_damping: float = 0.005  # N m s / rad
    # Ground, Eq. (5): G_y = k * y^3 * (1 + b * dy/dt), y = penetration / length_unit.
    ground_k: float = 2.5e5  # N
    ground_b: float = 3.3  # s per velocity_unit
    ground_length_unit: float = 0.04  # m: y is depth over the foot length l1 (calibration C0)
    ground_velocity_unit: float = 1.0  # m/s
    stiction_stiffness: float = 5000.0  # N/m, tangential anchor spring
    stiction_damping: float = 20.0  # N s/m
    # How Eq. (5) switches between stiction and sliding: "force" (the point slides once the
    # force that holds it exceeds mu_stick G_y, then with mu_slide G_y) or "velocity" (the
    # paper's words, "switches ... when the velocity of the foot becomes lower or higher than
    # the specified limit": it slides while mu_slide |x'| > mu_stick, x' in slide_velocity_unit,
    # with G_x = mu_slide x' G_y, and sticks otherwise with no force cap).
    stiction_law: str = "force"
    slide_velocity_unit: float = 1.0  # m/s
    hip_width: float = 0.03  # m, lateral offset of each leg (visual only; the model is planar)

    @property
    def shank(self) -> float:
        return self.shank_upper + self.shank_mid + self.shank_lower

    @property
    def stand_height(self) -> float:
        """Hip height with straight legs and flat feet, m."""
        return self.thigh + self.shank + self.ankle_height

    @property
    def total_mass(self) -> float:
        return self.mass_body + self.mass_thighs + self.mass_shanks + self.mass_feet


def _site_positions(g: Geometry) -> dict[str, tuple[str, tuple[float, float]]]:
    """Spring attachment and contact sites: name -> (segment, (x, z) in the segment frame)."""
    a = g.attach_offset
    return {
        "hip_front": ("body", (g.hip_front, 0.0)),
        "hip_back": ("body", (-g.hip_back, 0.0)),
        "gastro_origin": ("thigh", (-a, -(g.thigh - g.gastro_origin))),
        "rf_insert": ("shank", (a, -g.shank_upper)),
        "bf_insert": ("shank", (-a, -g.shank_upper)),
        "ta_origin": ("shank", (a, -(g.shank_upper + g.shank_mid))),
        "ta_insert": ("foot", (g.foot_front, -g.ankle_height)),
        "heel": ("foot", (-g.heel, -g.ankle_height)),
        "toe": ("foot", (g.foot_front, -g.ankle_height)),
    }


# Spring -> (origin site, insertion site)
SPRING_SITES = {
    "11": ("hip_back", "bf_insert"),
    "12": ("ta_origin", "ta_insert"),
    "21": ("hip_front", "rf_insert"),
    "22": ("gastro_origin", "heel"),
}


def _rot_y(a: float, v) -> np.ndarray:
    """Rotate the planar (x, z) vector v by angle a about MuJoCo's +y axis."""
    c, s = math.cos(a), math.sin(a)
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])


def pose_points(g: Geometry, hip: float = 0.0, knee: float = 0.0,
                ankle: float = 0.0) -> dict[str, np.ndarray]:
    """World (x, z) of every site of one leg at joint angles in degrees (hip at the origin).

    Hip and ankle hinges turn about -y and the knee about +y (see build_xml), so the thigh's
    orientation about +y is -hip, the shank's -hip + knee, the foot's -hip + knee - ankle.
    """
    h, k, a = (math.radians(v) for v in (hip, knee, ankle))
    frames = {"body": (np.zeros(2), 0.0), "thigh": (np.zeros(2), -h)}
    knee_pos = _rot_y(-h, (0.0, -g.thigh))
    frames["shank"] = (knee_pos, -h + k)
    frames["foot"] = (knee_pos + _rot_y(-h + k, (0.0, -g.shank)), -h + k - a)
    out = {}
    for name, (seg, xz) in _site_positions(g).items():
        o, ang = frames[seg]
        out[name] = o + _rot_y(ang, xz)
    return out


def reference_pose_points(g: Geometry) -> dict[str, np.ndarray]:
    """World (x, z) of every site at the strings' reference pose (string_ref_*), hip at 0."""
    return pose_points(g, g.string_ref_hip, g.string_ref_knee, g.string_ref_ankle)


def path_lengths(g: Geometry, hip: float = 0.0, knee: float = 0.0,
                 ankle: float = 0.0) -> dict[str, float]:
    """Straight-line site-to-site length of each spring's path at a pose (degrees), m."""
    p = pose_points(g, hip, knee, ankle)
    return {s: float(np.linalg.norm(p[a] - p[b])) for s, (a, b) in SPRING_SITES.items()}


def reference_path_lengths(g: Geometry) -> dict[str, float]:
    """Straight-line site-to-site length of each spring's path at the reference pose, m."""
    return path_lengths(g, g.string_ref_hip, g.string_ref_knee, g.string_ref_ankle)


def string_lengths(g: Geometry) -> dict[str, float]:
    """Length of the inextensible string in series with each spring (m), per docs/model.md."""
    if g.string_reference is None:
        return {s: 0.0 for s in SPRINGS}
    ref = preset(g.string_reference)
    off = dict(zip(SPRINGS, g.string_offset))
    return {s: max(0.0, L - float(ref[f"S.N{s}"]) + off[s])
            for s, L in reference_path_lengths(g).items()}


def _inertia_rod(mass: float, length: float) -> float:
    return mass * length**2 / 12.0 + 1e-7


def build_xml(g: Geometry = Geometry(), native: bool = False,
              spring_values: dict[str, float] | None = None) -> str:
    """MJCF of the biped.

    Args:
      g: geometry.
      native: False (the simulator's model): no MuJoCo contacts, constraints or tendon springs;
        forces come from `biped_opt.sim.forces`. True: MuJoCo's own floor contacts, joint limits and
        dead-band tendon springs (`springlength="0 N"`), for the viewer and the C-engine
        benchmark; its ground and damping only approximate Eq. (2) and (5).
      spring_values: dotted-name parameters (S.K11 ...) used for the native tendon springs.
    """
    sites = _site_positions(g)
    m_thigh, m_shank, m_foot = g.mass_thighs / 2, g.mass_shanks / 2, g.mass_feet / 2
    strings = string_lengths(g)
    kr, ka = (tuple(math.radians(v) for v in r) for r in (g.knee_range, g.ankle_range))

    def site_xml(name: str, leg: str, seg: str, y: float) -> str:
        s, (x, z) = sites[name]
        assert s == seg
        return f'<site name="{name}_{leg}" pos="{x:.6f} {y:.6f} {z:.6f}" size="0.004"/>'

    contact_attr = 'contype="0" conaffinity="0"'
    legs_xml = []
    for i, leg in enumerate(LEGS):
        y = g.hip_width * (1 if i == 0 else -1)
        rgba = "0.85 0.35 0.2 1" if leg == "r" else "0.2 0.45 0.85 1"
        lim = lambda r: f'limited="true" range="{r[0]:.6f} {r[1]:.6f}"' if native else ""
        foot_geoms = (
            f'<geom name="heel_geom_{leg}" type="sphere" size="0.004" '
            f'pos="{-g.heel} 0 {-g.ankle_height}" {"" if native else contact_attr}/>'
            f'<geom name="toe_geom_{leg}" type="sphere" size="0.004" '
            f'pos="{g.foot_front} 0 {-g.ankle_height}" {"" if native else contact_attr}/>')
        legs_xml.append(f"""
      <body name="thigh_{leg}" pos="0 {y} 0">
        <joint name="hip_{leg}" type="hinge" axis="0 -1 0" armature="{g.hip_armature}"/>
        <inertial pos="0 0 {-g.thigh / 2}" mass="{m_thigh}" diaginertia="{_inertia_rod(m_thigh, g.thigh)} {_inertia_rod(m_thigh, g.thigh)} 1e-7"/>
        <geom type="capsule" fromto="0 0 0 0 0 {-g.thigh}" size="0.006" rgba="{rgba}" {contact_attr}/>
        {site_xml("gastro_origin", leg, "thigh", 0)}
        <body name="shank_{leg}" pos="0 0 {-g.thigh}">
          <joint name="knee_{leg}" type="hinge" axis="0 1 0" armature="{g.joint_armature}" {lim(kr)}/>
          <inertial pos="0 0 {-g.shank / 2}" mass="{m_shank}" diaginertia="{_inertia_rod(m_shank, g.shank)} {_inertia_rod(m_shank, g.shank)} 1e-7"/>
          <geom type="capsule" fromto="0 0 0 0 0 {-g.shank}" size="0.005" rgba="{rgba}" {contact_attr}/>
          {site_xml("rf_insert", leg, "shank", 0)}
          {site_xml("bf_insert", leg, "shank", 0)}
          {site_xml("ta_origin", leg, "shank", 0)}
          <body name="foot_{leg}" pos="0 0 {-g.shank}">
            <joint name="ankle_{leg}" type="hinge" axis="0 -1 0" armature="{g.joint_armature}" {lim(ka)}/>
            <inertial pos="{(g.foot_front - g.heel) / 2} 0 {-g.ankle_height * 0.7}" mass="{m_foot}" diaginertia="{_inertia_rod(m_foot, g.foot_front + g.heel)} {_inertia_rod(m_foot, g.foot_front + g.heel)} 1e-7"/>
            <geom type="capsule" fromto="{-g.heel} 0 {-g.ankle_height} {g.foot_front} 0 {-g.ankle_height}" size="0.003" rgba="{rgba}" {contact_attr}/>
            <geom type="capsule" fromto="0 0 0 {-g.heel} 0 {-g.ankle_height}" size="0.003" rgba="{rgba}" {contact_attr}/>
            <geom type="capsule" fromto="0 0 0 {g.foot_front} 0 {-g.ankle_height}" size="0.003" rgba="{rgba}" {contact_attr}/>
            {foot_geoms}
            {site_xml("ta_insert", leg, "foot", 0)}
            {site_xml("heel", leg, "foot", 0)}
            {site_xml("toe", leg, "foot", 0)}
          </body>
        </body>
      </body>""")

    body_sites = "".join(
        f'<site name="{n}_{leg}" pos="{sites[n][1][0]} {g.hip_width * (1 if i == 0 else -1)} 0" size="0.004"/>'
        for i, leg in enumerate(LEGS) for n in ("hip_front", "hip_back"))

    tendons = []
    for leg in LEGS:
        for s in SPRINGS:
            a, b = SPRING_SITES[s]
            extra = ""
            if native and spring_values is not None:
                rest = float(spring_values[f"S.N{s}"]) + strings[s]
                extra = (f'stiffness="{float(spring_values[f"S.K{s}"])}" '
                         f'damping="{float(spring_values[f"S.D{s}"])}" springlength="0 {rest:.6f}"')
            tendons.append(f'<spatial name="S{s}_{leg}" width="0.0015" {extra}>'
                           f'<site site="{a}_{leg}"/><site site="{b}_{leg}"/></spatial>')

    actuators = "".join(
        f'<position name="servo_{leg}" joint="hip_{leg}" kp="{g.servo_kp}" kv="{g.servo_kv}" '
        f'forcelimited="true" forcerange="{-g.servo_torque} {g.servo_torque}"/>' for leg in LEGS)

    flags = ('<flag contact="disable" constraint="disable" gravity="enable"/>' if not native else "")
    floor = ('<geom name="floor" type="plane" size="5 1 0.1" rgba="0.8 0.8 0.8 1" '
             'friction="0.75 0.005 0.0001" solref="0.004 1"/>' if native else
             f'<geom name="floor" type="plane" size="5 1 0.1" rgba="0.8 0.8 0.8 1" {contact_attr}/>')
    solver = 'iterations="4" ls_iterations="8"' if native else ""
    return f"""<mujoco model="iida_rummel_seyfarth_biped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="Euler" {solver}>
    {flags}
  </option>
  <worldbody>
    <light pos="0 -1 1" dir="0 1 -1"/>
    {floor}
    <body name="body" pos="0 0 {g.stand_height}">
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="{g.mass_body}" diaginertia="1e-3 1e-3 1e-3"/>
      <geom type="box" size="{max(g.hip_front, g.hip_back)} {g.hip_width + 0.01} 0.01" rgba="0.5 0.5 0.5 1" {contact_attr}/>
      {body_sites}
      {"".join(legs_xml)}
    </body>
  </worldbody>
  <tendon>
    {"".join(tendons)}
  </tendon>
  <actuator>
    {actuators}
  </actuator>
</mujoco>
"""


def build_model(g: Geometry = Geometry()) -> mujoco.MjModel:
    """The simulator's MuJoCo model (explicit forces; no contact or constraint stages), a new one
    on every call; the simulator's own, built once per geometry, is `compiled.compiled(g).mj`."""
    return mujoco.MjModel.from_xml_string(build_xml(g))


@dataclasses.dataclass(frozen=True)
class Indices:
    """Addresses into qpos/qvel/site/tendon arrays, read from a model by `indices`."""

    root_x: int
    root_z: int
    hip: tuple[int, int]  # (right, left) qpos == dof addresses (all joints are 1-dof)
    knee: tuple[int, int]
    ankle: tuple[int, int]
    contact_sites: tuple[int, ...]  # (r heel, r toe, l heel, l toe)
    contact_bodies: tuple[int, ...]
    tendons: tuple[int, ...]  # (r S11, S12, S21, S22, l S11, ...)
    body_ids: dict  # segment name -> body id (for stick figures)


def indices(m: mujoco.MjModel) -> Indices:
    """The addresses of the simulator's model `m` (`build_model`); the simulator reads them once
    per geometry from `compiled.compiled(g).indices`."""
    j = lambda n: int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)])
    site = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n)
    sites = tuple(site(f"{c}_{leg}") for leg in LEGS for c in CONTACTS)
    bodies = {f"{seg}_{leg}": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{seg}_{leg}")
              for seg in ("thigh", "shank", "foot") for leg in LEGS}
    bodies["body"] = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "body")
    return Indices(
        root_x=j("root_x"), root_z=j("root_z"),
        hip=(j("hip_r"), j("hip_l")), knee=(j("knee_r"), j("knee_l")),
        ankle=(j("ankle_r"), j("ankle_l")),
        contact_sites=sites,
        contact_bodies=tuple(int(m.site_bodyid[s]) for s in sites),
        tendons=tuple(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"S{s}_{leg}")
                      for leg in LEGS for s in SPRINGS),
        body_ids=bodies,
    )
