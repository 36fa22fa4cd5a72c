"""MuJoCo model of the Kawada NEXTAGE (HiroNX) dual-arm robot, built with :class:`mujoco.MjSpec`.

Everything here comes from ``shared/design/nextage-kinematics.md`` (the "fact sheet", cited as FS §n) unless a
comment says it is an estimate. Frames: x forward, y left, z up. The robot base frame is the ``WAIST`` body
(chest-yaw origin, top of the pedestal), placed at :attr:`RobotConfig.waist_pos` in the world (world z = 0 is
the floor).

What is modelled:

* a static pedestal + waist column, the chest yaw ``CHEST_JOINT0`` (head omitted: a fixed box on the chest),
* two 6-DoF arms ``LARM_JOINT0..5`` / ``RARM_JOINT0..5`` with the fact sheet's origins, axes, limits, masses,
  inertias (diagonal; the small off-diagonals of FS §2 are dropped) and one primitive collision shape per link,
* position servos (actuators named like their joints; MuJoCo ``intvelocity``: the setpoint is the actuator's
  activation ``data.act``, ramped by ``data.ctrl``) with gains derived from a servo bandwidth and the joint's
  effective inertia at the SRDF ``init_rtm`` pose, and gravity compensation routed through the actuators
  (``actgravcomp``), as an industrial controller does,
* a parallel-jaw gripper per hand: two slide fingers coupled by a joint equality, driven through a fixed tendon
  (the opening width) by a position actuator ``rgripper`` / ``lgripper`` whose ``forcerange`` is the grip force,
* a wrist force/torque sensor on the right arm: body ``RARM_FT`` welded at the flange holding site
  ``rwrist_ft`` with MuJoCo ``force``/``torque`` sensors ``rwrist_force``/``rwrist_torque``,
* a TCP site ``rtcp`` / ``ltcp`` between the fingertips whose z axis is the approach direction.

Tool frame convention (TCP and F/T site alike): z = approach (= -x of ``*ARM_JOINT5_Link``, the roll axis),
y = the jaw closing axis (= +y of ``*ARM_JOINT5_Link``), x = y × z (= +z of ``*ARM_JOINT5_Link``).

Collision bits: robot 4 / 3, the left arm's contype and the right arm's conaffinity with ``ARM_CONTACT_BIT`` added
(the arms touch each other, never themselves); the table of what collides with what is in
:mod:`harnesspick.sim.collision_bits`. The pedestal is static, so it makes no contacts with the (static) floor.
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harnesspick.sim.collision_bits import (
    ARM_CONTACT_BIT,
    ENV_CONAFFINITY,
    ENV_CONTYPE,
    ROBOT_CONAFFINITY,
    ROBOT_CONTYPE,
)

ARM_PREFIX = {"left": "LARM", "right": "RARM"}
HAND_BODY = {"left": "LHAND", "right": "RHAND"}
TCP_SITE = {"left": "ltcp", "right": "rtcp"}
GRIPPER_ACTUATOR = {"left": "lgripper", "right": "rgripper"}
GRIPPER_TENDON = {"left": "lgripper_width", "right": "rgripper_width"}
GRASP_WELD = {"left": "lgrasp_weld", "right": "rgrasp_weld"}
FINGER_JOINTS = {"left": ("LHAND_FINGER0", "LHAND_FINGER1"), "right": ("RHAND_FINGER0", "RHAND_FINGER1")}
FT_BODY = "RARM_FT"
FT_SITE = "rwrist_ft"
FT_FORCE_SENSOR = "rwrist_force"
FT_TORQUE_SENSOR = "rwrist_torque"
CHEST_JOINT = "CHEST_JOINT0"


def arm_joint_names(side: str) -> list[str]:
    """Joint (and actuator) names J0..J5 of one arm."""
    return [f"{ARM_PREFIX[side]}_JOINT{i}" for i in range(6)]


# --- Fact sheet tables (left arm; the right arm is mirrored in _arm_table) -------------------------------------
# FS §1: origin xyz in the parent link frame, roll of the origin (rad), axis, limits (rad), max speed (rad/s, the
# VRML uvlimit), URDF effort (N m, "may be larger than real": used only as the servo torque clamp).
_LEFT_ARM = [
    # origin, roll, axis, lower, upper, vmax, effort
    ((0.0, 0.145, 0.370296), -0.261799, (0, 0, 1), -1.53589, 1.53589, 3.0020, 150.0),
    ((0.0, 0.0, 0.0), 0.0, (0, 1, 0), -2.44346, 1.0472, 2.3213, 200.0),
    ((0.0, 0.095, -0.25), 0.0, (0, 1, 0), -2.75762, 0.0, 3.9968, 100.0),
    ((-0.03, 0.0, 0.0), 0.0, (0, 0, 1), -1.8326, 2.87979, 4.6077, 100.0),
    ((0.0, 0.0, -0.235), 0.0, (0, 1, 0), -1.74533, 1.74533, 3.9095, 100.0),
    ((-0.047, 0.0, -0.09), 0.0, (1, 0, 0), -2.84489, 2.84489, 5.2360, 100.0),
]
# FS §2: mass (kg), COM (left arm), diagonal inertia about the COM.
_LEFT_INERTIA = [
    (1.32626, (-0.0023, -0.0052, 0.0156), (2.075e-3, 2.403e-3, 1.419e-3)),
    (1.14898, (-0.0001, 0.0583, -0.1071), (1.542e-2, 1.471e-2, 1.266e-3)),
    (0.577518, (0.0000, 0.0017, -0.0715), (1.440e-3, 1.418e-3, 1.97e-4)),
    (0.457418, (0.0000, -0.0040, -0.2027), (6.92e-4, 6.89e-4, 1.35e-4)),
    (0.418434, (0.0024, 0.0038, -0.0577), (5.20e-4, 5.06e-4, 1.40e-4)),
    (1.05156, (-0.0485, 0.0000, -0.0389), (1.941e-3, 2.094e-3, 3.58e-4)),
]
# FS §3: one primitive per link (left arm), from the VRML mesh bounds: (type, pos, size) or capsule fromto.
_LEFT_SHAPES: list[tuple[str, tuple[float, ...], tuple[float, ...]]] = [
    ("capsule", (0.0, 0.007, -0.016, 0.0, 0.007, 0.050), (0.045,)),  # J0 shoulder yaw, r ~0.045
    ("capsule", (-0.0225, 0.115, -0.235, -0.0225, 0.115, -0.014), (0.05,)),  # J1 upper arm, r ~0.05
    ("box", (-0.017, 0.0215, -0.059), (0.052, 0.0625, 0.094)),  # J2 elbow
    ("box", (0.0, 0.013, -0.199), (0.036, 0.050, 0.059)),  # J3 forearm (wrist end)
    ("box", (-0.0035, 0.022, -0.046), (0.0375, 0.049, 0.070)),  # J4 wrist pitch
    ("box", (-0.0325, 0.0035, -0.032), (0.0325, 0.0335, 0.062)),  # J5 tool changer (x -0.065..0)
]

# SRDF poses (FS §1, rad). Right arm: negate J0, J3, J5.
INIT_RTM_LEFT = (0.010472, 0.0, -1.74533, -0.26529, 0.164061, -0.05585)
INIT_RTM_FACTORY_LEFT = (0.0, 0.0, -2.26893, 0.0, 0.0, 0.0)
OFFPOSE_LEFT = (-0.43633, -2.42601, -2.74017, -0.78540, 0.0, 0.0)
# Original cell's initial joints (original-code-facts §3, degrees), chest 0.
ORIGINAL_INIT_DEG = {"right": (-10.0, -25.7, -127.5, 0.0, 0.0, 0.0), "left": (23.0, -25.7, -127.5, -7.0, 0.0, 0.0)}


def mirror_pose(left: tuple[float, ...]) -> tuple[float, ...]:
    """Right-arm joint vector of a left-arm SRDF pose (negate J0, J3, J5)."""
    return (-left[0], left[1], left[2], -left[3], left[4], -left[5])


def named_poses() -> dict[str, dict[str, np.ndarray]]:
    """Named joint vectors (rad) per group ("chest", "left", "right"): SRDF poses and the original cell's home."""
    out = {}
    for name, left in (
        ("init_rtm", INIT_RTM_LEFT),
        ("init_rtm_factory", INIT_RTM_FACTORY_LEFT),
        ("offpose", OFFPOSE_LEFT),
    ):
        right = mirror_pose(left) if name != "init_rtm_factory" else left
        out[name] = {"chest": np.zeros(1), "left": np.array(left), "right": np.array(right)}
    out["original_home"] = {
        "chest": np.zeros(1),
        "left": np.radians(ORIGINAL_INIT_DEG["left"]),
        "right": np.radians(ORIGINAL_INIT_DEG["right"]),
    }
    return out


# Tool-frame orientation relative to *ARM_JOINT5_Link: rotation about y by -90 deg (z_tool = -x_J5).
TOOL_QUAT_IN_J5 = (math.sqrt(0.5), 0.0, -math.sqrt(0.5), 0.0)


class RobotConfig(BaseModel):
    """Physical parameters of the simulated NEXTAGE. Every default names its source."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    waist_pos: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.97), description="WAIST origin in the world (m). FS §7: main.wrl fixes WAIST at z = 0.97."
    )
    waist_yaw: float = Field(0.0, description="Yaw of the WAIST frame in the world (rad).")
    # Servo: bandwidth and damping ratio of each joint's position loop around its effective inertia at init_rtm.
    servo_bandwidth_hz: float = Field(
        32.0,
        description="Natural frequency of the joint position loops (Hz). Chosen by measurement (robot alone,"
        " stop from full wrist speed, 10 ms control period): 16 Hz left up to 37 % of the speed after one"
        " period and tracked a 300 deg/s swing within 9 mrad; 32 Hz (with damping ratio 1.3) leaves < 7 %"
        " and tracks within 2 mrad. omega*dt = 0.40 at dt 2 ms, well inside the explicit-stiffness limit (~2).",
    )
    servo_damping_ratio: float = Field(
        1.3, description="Damping ratio of the joint position loops (slightly over-damped: less overshoot on stop)."
    )
    armature: tuple[float, float, float, float, float, float] = Field(
        (0.05, 0.05, 0.03, 0.01, 0.01, 0.01),
        description="Reflected rotor inertia per arm joint J0..J5 (kg m^2). Estimate: harmonic-drive robots of"
        " this size have rotor inertia ~1e-6..5e-6 kg m^2 behind ratios ~100..160, i.e. 0.01..0.1 kg m^2; the"
        " VRML rotorInertia 0.5 is a placeholder (FS §1).",
    )
    chest_armature: float = Field(0.1, description="Chest yaw reflected inertia (kg m^2), estimate as above.")
    joint_damping: float = Field(0.2, description="Passive joint damping (N m s/rad). FS §1: URDF damping 0.2.")
    gravity_compensation: bool = Field(
        True,
        description="Cancel the links' gravity through the actuators (actgravcomp), like the robot's"
        " controller; the wrist sensor still feels the hand's and load's weight.",
    )
    # Gripper (original-code-facts §6.1: SMC-type pneumatic parallel jaws, 48 mm open width, sim 2 x 26 mm).
    gripper_stroke: float = Field(
        0.048, description="Max opening between the pads (m). Original cell: 48 mm open width."
    )
    grip_force: float = Field(
        20.0,
        description="Squeeze force of each jaw on the object (N). Estimate: a 16 mm-bore pneumatic parallel"
        " gripper at 0.5 MPa has 100 N on the piston; small SMC-type parallel grippers of that bore are rated"
        " about 20-30 N per finger. 20 N x 2 pads x mu 1 holds ~4 kg, far above a 0.1 kg harness.",
    )
    gripper_close_speed: float = Field(
        0.5,
        description="Free closing/opening speed of the jaws (m/s, width rate): the full 48 mm in ~0.1 s,"
        " typical of small pneumatic grippers. Implemented as actuator damping kv = grip_force / speed.",
    )
    pad_half_width: float = Field(
        0.00625,
        description="Effective lever arm of the grasp's friction torque (m): a cable lying across a 25 mm pad, "
        "pressed uniformly along it, resists pivoting with mu F L / 4 per pad (L / 4 = 6.25 mm).",
    )
    gripper_finger_mass: float = Field(0.02, description="Mass of each finger (kg). Estimate.")
    gripper_armature: float = Field(
        0.05,
        description="Reflected mass on each finger slide (kg): piston and mechanism; also keeps the"
        " stiff jaw servo stable at dt 2 ms. Estimate.",
    )
    hand_mass: float = Field(
        0.40,
        description="Chuck-hand body mass (kg), taken out of the 1.05 kg RARM_JOINT5_Link (FS §2 says that link"
        " seems to include tool changer and hand). Estimate for a 97x110x88 mm pneumatic hand.",
    )
    pad_friction: tuple[float, float, float] = Field(
        (1.0, 0.005, 0.0001),
        description="Finger pad friction (sliding, torsional m, rolling m). Rubber on PVC insulation: mu ~0.8-1.2"
        " (estimate); MuJoCo uses the max of the two geoms, so pads dominate the harness's 0.6.",
    )
    pad_solimp: tuple[float, float, float] = Field(
        (0.98, 0.995, 0.001),
        description="Pad contact impedance. MuJoCo's soft contacts let a held part creep under load; measured"
        " with a 0.1 kg capsule held by 20 N jaws (impratio 1): default solimp (0.9, 0.95) creeps 0.76 mm/s,"
        " (0.98, 0.995) 0.16 mm/s, (0.99, 0.999) 0.08 mm/s but diverged with impratio 10. impratio 10 (a cell"
        " option) cuts the creep a further ~10x.",
    )
    pad_condim: int = Field(4, description="Pad contact dimension: 4 adds torsional friction (FS §8).")
    link_friction: float = Field(0.5, description="Sliding friction of the arm links and hand body.")
    contact_solref: tuple[float, float] = Field(
        (0.004, 1.0), description="solref of robot geoms (physics-study §9: 0.004 on contacts)."
    )
    pedestal_collides: bool = Field(
        True, description="Pedestal/column collide with harnesses that fall on them (static: no floor contacts)."
    )

    def key(self) -> str:
        return self.model_dump_json()


def _quat_x(angle: float) -> list[float]:
    return [math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0]


def _arm_table(side: str):
    """Joint, inertia and shape tables for one side, mirrored for the right arm (FS §1-3)."""
    s = 1.0 if side == "left" else -1.0
    joints = []
    for i, (org, roll, axis, lo, hi, vmax, eff) in enumerate(_LEFT_ARM):
        org = (org[0], s * org[1], org[2])
        roll = s * roll
        if side == "right":
            if i == 3:  # FS §1: RARM_JOINT3 -2.87979 / 1.8326
                lo, hi = -2.87979, 1.8326
            if i == 2:  # right elbow is slower (215 deg/s)
                vmax = 3.7525
        joints.append((org, roll, axis, lo, hi, vmax, eff))
    inertia = [(m, (c[0], s * c[1], c[2]), diag) for m, c, diag in _LEFT_INERTIA]
    shapes = []
    for kind, pos, size in _LEFT_SHAPES:
        if kind == "capsule":
            pos = (pos[0], s * pos[1], pos[2], pos[3], s * pos[4], pos[5])
        else:
            pos = (pos[0], s * pos[1], pos[2])
        shapes.append((kind, pos, size))
    return joints, inertia, shapes


def arm_limits(side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, max speed) of an arm's joints J0..J5 (rad, rad/s), from FS §1."""
    joints, _, _ = _arm_table(side)
    return (
        np.array([j[3] for j in joints]),
        np.array([j[4] for j in joints]),
        np.array([j[5] for j in joints]),
    )


CHEST_LIMITS = (-2.84489, 2.84489, 1.9199)  # FS §1


def _robot_geom(
    body: mujoco.MjsBody, cfg: RobotConfig, name: str | None = None, arm: str | None = None, **kw
) -> mujoco.MjsGeom:
    g = body.add_geom(**kw)
    if name:
        g.name = name
    g.contype = ROBOT_CONTYPE | (ARM_CONTACT_BIT if arm == "left" else 0)
    g.conaffinity = ROBOT_CONAFFINITY | (ARM_CONTACT_BIT if arm == "right" else 0)
    g.condim = 3
    g.friction = [cfg.link_friction, 0.005, 0.0001]
    g.solref = list(cfg.contact_solref)
    g.density = 0.0  # masses are explicit
    g.group = 2
    return g


_BOX = mujoco.mjtGeom.mjGEOM_BOX
_CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
_CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER


def _angle_range(spec: mujoco.MjSpec, lo: float, hi: float) -> list[float]:
    """A hinge range in the spec's angle unit (MjSpec defaults to degrees, as MJCF does)."""
    if spec.compiler.degree:
        return [math.degrees(lo), math.degrees(hi)]
    return [lo, hi]


def _set_inertial(body: mujoco.MjsBody, mass: float, com, diag) -> None:
    body.explicitinertial = True
    body.mass = mass
    body.ipos = list(com)
    body.inertia = list(diag)


def _box_inertia(mass: float, half) -> tuple[float, float, float]:
    x, y, z = (2 * h for h in half)
    return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)


# Hand geometry in the hand frame (origin at the flange, x = -0.065 in J5_Link; axes = J5_Link axes). FS §3.
_HAND_BOX_POS = (-0.0485, 0.0, -0.009)  # chuck body x -0.162..-0.065 in J5_Link
_HAND_BOX_HALF = (0.0485, 0.055, 0.044)
_FINGER_POS = (-0.1155, 0.0, -0.0108)  # finger x -0.162..-0.199 in J5_Link (joined to the body), z -0.0148..-0.0068
# 37 mm long (to the body), 8 mm thick along the closing axis, 25 mm wide: the original cell's SMC fingers
# (original-code-facts sec. 1.1, hand.yaml smc_ft: finger_width 8, finger_length 25 mm), which FGE's hand model
# assumes; the ChuckHand mesh fingers (FS sec. 3: 15.2 x 8 mm) are a different, narrower hand.
_FINGER_HALF = (0.0185, 0.004, 0.0125)
TCP_IN_HAND = (-0.125, 0.0, -0.0108)  # x = -0.190 in J5_Link: between the fingertips, 9 mm from the tips
FLANGE_IN_J5 = (-0.065, 0.0, 0.0)  # FS §4


def _add_hand(parent: mujoco.MjsBody, side: str, cfg: RobotConfig, spec: mujoco.MjSpec) -> None:
    letter = "r" if side == "right" else "l"
    hand = parent.add_body()
    hand.name = HAND_BODY[side]
    if side == "right":
        hand.pos = [0.0, 0.0, 0.0]  # under the F/T body, itself at the flange
    else:
        hand.pos = list(FLANGE_IN_J5)
    _set_inertial(hand, cfg.hand_mass, _HAND_BOX_POS, _box_inertia(cfg.hand_mass, _HAND_BOX_HALF))
    hand.gravcomp = 1.0 if cfg.gravity_compensation else 0.0
    _robot_geom(hand, cfg, f"{HAND_BODY[side]}_body", arm=side, type=_BOX, pos=list(_HAND_BOX_POS),
                size=list(_HAND_BOX_HALF))
    tcp = hand.add_site()
    tcp.name = TCP_SITE[side]
    tcp.pos = list(TCP_IN_HAND)
    tcp.quat = list(TOOL_QUAT_IN_J5)
    tcp.size = [0.004, 0.004, 0.004]
    tcp.group = 3

    half_stroke = cfg.gripper_stroke / 2
    names = FINGER_JOINTS[side]
    for k, sign in enumerate((1.0, -1.0)):
        f = hand.add_body()
        f.name = names[k]
        f.pos = list(_FINGER_POS)
        _set_inertial(
            f,
            cfg.gripper_finger_mass,
            (0.0, sign * _FINGER_HALF[1], 0.0),
            _box_inertia(cfg.gripper_finger_mass, _FINGER_HALF),
        )
        f.gravcomp = 1.0 if cfg.gravity_compensation else 0.0
        j = f.add_joint()
        j.name = names[k]
        j.type = mujoco.mjtJoint.mjJNT_SLIDE
        j.axis = [0.0, sign, 0.0]  # positive = opening; q = distance of the pad from the hand's mid-plane
        j.range = [0.0, half_stroke]
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.armature = cfg.gripper_armature
        j.damping = [0.0, 0.0, 0.0]
        j.solref_limit = [0.005, 1.0]  # stiff end stops: closing on nothing stops at width ~0
        j.actgravcomp = True
        g = _robot_geom(
            f, cfg, f"{names[k]}_pad", arm=side, type=_BOX, pos=[0.0, sign * _FINGER_HALF[1], 0.0],
            size=list(_FINGER_HALF),
        )
        g.friction = list(cfg.pad_friction)
        g.condim = cfg.pad_condim
        g.solimp = [*cfg.pad_solimp, 0.5, 2.0]
        # Explicit, so a cell's stiffer default (solref 0.004 for cable contacts) does not apply: a 20 N squeeze on
        # a 2 g cable link at a 4 ms time constant diverged at dt = 2 ms; 10 ms is stable (5 x dt).
        g.solref = [0.01, 1.0]
        g.priority = 1  # pad friction/condim win over anything they touch
    # The friction-limited grasp constraint (see gripper.SimGripper): a weld from the hand to whichever cable link the
    # jaws pinch, inactive until a grasp; its target body is set at grasp time.
    weld = spec.add_equality()
    weld.name = GRASP_WELD[side]
    weld.type = mujoco.mjtEq.mjEQ_WELD
    weld.objtype = mujoco.mjtObj.mjOBJ_BODY
    weld.name1 = HAND_BODY[side]
    weld.name2 = "world"
    weld.active = False
    weld.solref = [0.01, 1.0]
    # Jaws coupled like a rack-and-pinion parallel gripper: q1 = q0.
    eq = spec.add_equality()
    eq.name = f"{letter}gripper_couple"
    eq.type = mujoco.mjtEq.mjEQ_JOINT
    eq.name1 = names[0]
    eq.name2 = names[1]
    eq.data[0:5] = [0.0, 1.0, 0.0, 0.0, 0.0]
    eq.solref = [0.005, 1.0]
    # Opening width = q0 + q1; the actuator force acts on each jaw in full, so forcerange = squeeze per jaw.
    ten = spec.add_tendon()
    ten.name = GRIPPER_TENDON[side]
    ten.wrap_joint(names[0], 1.0)
    ten.wrap_joint(names[1], 1.0)
    act = spec.add_actuator()
    act.name = GRIPPER_ACTUATOR[side]
    act.target = GRIPPER_TENDON[side]
    act.trntype = mujoco.mjtTrn.mjTRN_TENDON
    kp = cfg.grip_force / 0.002  # force saturates once the jaws are blocked 2 mm short of the setpoint
    kv = cfg.grip_force / cfg.gripper_close_speed
    act.set_to_position(kp=kp, kv=kv)
    act.ctrlrange = [-0.01, cfg.gripper_stroke]  # below 0: squeeze command (jaws stop at 0 or on the object)
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = [-cfg.grip_force, cfg.grip_force]
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def _add_arm(chest: mujoco.MjsBody, side: str, cfg: RobotConfig, spec: mujoco.MjSpec, gains) -> None:
    joints, inertia, shapes = _arm_table(side)
    prefix = ARM_PREFIX[side]
    parent = chest
    for i in range(6):
        org, roll, axis, lo, hi, vmax, eff = joints[i]
        b = parent.add_body()
        b.name = f"{prefix}_JOINT{i}_Link"
        b.pos = list(org)
        b.quat = _quat_x(roll)
        m, com, diag = inertia[i]
        if i == 5:
            m, com, diag = _j5_remainder(side, cfg)
        _set_inertial(b, m, com, diag)
        b.gravcomp = 1.0 if cfg.gravity_compensation else 0.0
        j = b.add_joint()
        j.name = f"{prefix}_JOINT{i}"
        j.type = mujoco.mjtJoint.mjJNT_HINGE
        j.axis = list(axis)
        j.range = _angle_range(spec, lo, hi)
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.armature = cfg.armature[i]
        j.damping = [cfg.joint_damping, 0.0, 0.0]
        j.actgravcomp = cfg.gravity_compensation
        kind, pos, size = shapes[i]
        if kind == "capsule":
            _robot_geom(b, cfg, f"{prefix}_JOINT{i}_geom", arm=side, type=_CAPSULE, fromto=list(pos),
                        size=[size[0], 0, 0])
        else:
            _robot_geom(b, cfg, f"{prefix}_JOINT{i}_geom", arm=side, type=_BOX, pos=list(pos), size=list(size))
        _add_servo(spec, j.name, lo, hi, eff, gains)
        parent = b
    j5 = parent
    if side == "right":
        ft = j5.add_body()
        ft.name = FT_BODY
        ft.pos = list(FLANGE_IN_J5)
        site = ft.add_site()
        site.name = FT_SITE
        site.quat = list(TOOL_QUAT_IN_J5)
        site.size = [0.006, 0.006, 0.006]
        site.group = 3
        fs = spec.add_sensor()
        fs.name = FT_FORCE_SENSOR
        fs.type = mujoco.mjtSensor.mjSENS_FORCE
        fs.objtype = mujoco.mjtObj.mjOBJ_SITE
        fs.objname = FT_SITE
        ts = spec.add_sensor()
        ts.name = FT_TORQUE_SENSOR
        ts.type = mujoco.mjtSensor.mjSENS_TORQUE
        ts.objtype = mujoco.mjtObj.mjOBJ_SITE
        ts.objname = FT_SITE
        _add_hand(ft, side, cfg, spec)
    else:
        _add_hand(j5, side, cfg, spec)


def _j5_remainder(side: str, cfg: RobotConfig):
    """J5 link inertial minus the separately modelled hand and fingers, keeping the FS §2 total mass and COM."""
    m_tot, com_tot, diag = _arm_table(side)[1][5]
    com_tot = np.array(com_tot)
    flange = np.array(FLANGE_IN_J5)
    parts = [(cfg.hand_mass, flange + np.array(_HAND_BOX_POS))]
    for sign in (1.0, -1.0):
        parts.append((cfg.gripper_finger_mass, flange + np.array(_FINGER_POS) + [0.0, sign * _FINGER_HALF[1], 0.0]))
    m_parts = sum(p[0] for p in parts)
    m_rest = m_tot - m_parts
    if m_rest <= 0.05:
        raise ValueError(f"hand ({m_parts:.3f} kg) leaves too little of the {m_tot} kg J5 link")
    com = (m_tot * com_tot - sum(m * c for m, c in parts)) / m_rest
    scale = m_rest / m_tot
    return m_rest, tuple(com), tuple(d * scale for d in diag)


def _add_servo(spec: mujoco.MjSpec, joint: str, lo: float, hi: float, effort: float, gains) -> None:
    """Joint servo: MuJoCo ``intvelocity`` (the setpoint is the activation, integrating ``ctrl``).

    force = kp (act - q) - kv qdot, clamped to +-effort. The controller writes one setpoint *rate* per control
    period, so the setpoint ramps linearly between its updates (like a servo amplifier interpolating the
    controller's setpoints) instead of stepping, and Python runs once per period, not per physics step.
    """
    kp, kv = gains[joint]
    a = spec.add_actuator()
    a.name = joint
    a.target = joint
    a.trntype = mujoco.mjtTrn.mjTRN_JOINT
    a.set_to_intvelocity(kp=kp, kv=kv)
    # The setpoint carries a velocity feed-forward (kv/kp * v), so it may lead the joint a little past its
    # range; the joint limits stay hard, and the controller never plans past them.
    a.actrange = [lo - 0.5, hi + 0.5]
    a.actlimited = mujoco.mjtLimited.mjLIMITED_TRUE
    a.ctrlrange = [-100.0, 100.0]  # setpoint rate (rad/s); generous, the controller plans the real limits
    a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    a.forcerange = [-effort, effort]
    a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def _build(spec: mujoco.MjSpec, cfg: RobotConfig, gains) -> None:
    waist = spec.worldbody.add_body()
    waist.name = "WAIST"
    waist.pos = list(cfg.waist_pos)
    waist.quat = [math.cos(cfg.waist_yaw / 2), 0.0, 0.0, math.sin(cfg.waist_yaw / 2)]
    ped = _robot_geom(waist, cfg, "WAIST_pedestal", type=_BOX, pos=[-0.183, 0.0, -0.485], size=[0.294, 0.294, 0.485])
    col = _robot_geom(waist, cfg, "WAIST_column", type=_CYLINDER, pos=[0.0, 0.0, 0.115], size=[0.063, 0.115, 0])
    if not cfg.pedestal_collides:
        ped.contype = ped.conaffinity = col.contype = col.conaffinity = 0

    chest = waist.add_body()
    chest.name = "CHEST_JOINT0_Link"
    # FS §2: URDF 3.0 kg; VRML COM; inertia diag. The head (0.4 kg) is folded away (omitted).
    _set_inertial(chest, 3.0, (-0.0049, -0.0010, 0.3441), (0.06396, 0.03108, 0.05011))
    chest.gravcomp = 1.0 if cfg.gravity_compensation else 0.0
    j = chest.add_joint()
    j.name = CHEST_JOINT
    j.type = mujoco.mjtJoint.mjJNT_HINGE
    j.axis = [0, 0, 1]
    j.range = _angle_range(spec, CHEST_LIMITS[0], CHEST_LIMITS[1])
    j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    j.armature = cfg.chest_armature
    j.damping = [cfg.joint_damping, 0.0, 0.0]
    j.actgravcomp = cfg.gravity_compensation
    _robot_geom(chest, cfg, "CHEST_trunk", type=_BOX, pos=[-0.07, 0.0, 0.407], size=[0.112, 0.110, 0.147])
    # Head (fixed at zero pan/tilt): HEAD_JOINT0 origin z 0.5695, head box FS §3.
    _robot_geom(chest, cfg, "HEAD_box", type=_BOX, pos=[-0.0355, 0.0, 0.5695 + 0.084], size=[0.1195, 0.109, 0.104])
    _add_servo(spec, CHEST_JOINT, CHEST_LIMITS[0], CHEST_LIMITS[1], 100.0, gains)
    for side in ("left", "right"):
        _add_arm(chest, side, cfg, spec, gains)


def _servo_joint_names() -> list[str]:
    return [CHEST_JOINT, *arm_joint_names("left"), *arm_joint_names("right")]


def init_rtm_qpos(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Put both arms at the SRDF init_rtm pose (chest 0) in ``data.qpos`` and the servo setpoints there."""
    for side, q in (("left", INIT_RTM_LEFT), ("right", mirror_pose(INIT_RTM_LEFT))):
        for name, v in zip(arm_joint_names(side), q, strict=True):
            data.qpos[model.jnt_qposadr[model.joint(name).id]] = v
            act = model.actuator(name).id
            if model.actuator_actadr[act] >= 0:
                data.act[model.actuator_actadr[act]] = v


@functools.lru_cache(maxsize=16)
def _servo_gains(cfg_json: str) -> dict[str, tuple[float, float]]:
    """kp, kv per servo from the effective inertia 1/(M^-1)_ii at init_rtm (armature included)."""
    cfg = RobotConfig.model_validate_json(cfg_json)
    spec = mujoco.MjSpec()
    dummy = {n: (1.0, 0.0) for n in _servo_joint_names()}
    _build(spec, cfg, dummy)
    m = spec.compile()
    d = mujoco.MjData(m)
    init_rtm_qpos(m, d)
    mujoco.mj_forward(m, d)
    omega = 2 * math.pi * cfg.servo_bandwidth_hz
    gains = {}
    for name in _servo_joint_names():
        dof = m.jnt_dofadr[m.joint(name).id]
        e = np.zeros(m.nv)
        e[dof] = 1.0
        x = np.zeros(m.nv)
        mujoco.mj_solveM(m, d, x.reshape(1, -1), e.reshape(1, -1))
        inertia = 1.0 / x[dof]
        kp = inertia * omega**2
        kv = 2 * cfg.servo_damping_ratio * math.sqrt(kp * inertia)
        gains[name] = (kp, kv)
    return gains


def servo_gains(cfg: RobotConfig) -> dict[str, tuple[float, float]]:
    """The (kp, kv) that :func:`add_robot` gives each joint servo, by joint name."""
    return dict(_servo_gains(cfg.key()))


def add_robot(spec: mujoco.MjSpec, cfg: RobotConfig | None = None) -> None:
    """Add the NEXTAGE (pedestal, chest, two arms, grippers, right wrist F/T sensor) to ``spec.worldbody``."""
    cfg = cfg or RobotConfig()
    _build(spec, cfg, _servo_gains(cfg.key()))


def set_physics_options(spec: mujoco.MjSpec) -> None:
    """The project's solver settings (physics-study §9): dt 2 ms, CG 30 iterations, elliptic cones, implicitfast."""
    spec.option.timestep = 0.002
    spec.option.solver = mujoco.mjtSolver.mjSOL_CG
    spec.option.iterations = 30
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def robot_only_spec(cfg: RobotConfig | None = None) -> mujoco.MjSpec:
    """A spec with the project's options, a floor plane (environment bits) and the robot."""
    cfg = cfg or RobotConfig()
    spec = mujoco.MjSpec()
    spec.modelname = "nextage"
    set_physics_options(spec)
    floor = spec.worldbody.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [3.0, 3.0, 0.1]
    floor.contype = ENV_CONTYPE
    floor.conaffinity = ENV_CONAFFINITY
    add_robot(spec, cfg)
    return spec


@functools.lru_cache(maxsize=8)
def _robot_only_model(cfg_json: str) -> mujoco.MjModel:
    return robot_only_spec(RobotConfig.model_validate_json(cfg_json)).compile()


def robot_only_model(cfg: RobotConfig | None = None) -> mujoco.MjModel:
    """Compiled robot + floor (used for IK and tests). Cached per config: treat it as read-only."""
    return _robot_only_model((cfg or RobotConfig()).key())
