"""The simulated pneumatic parallel-jaw gripper of a NEXTAGE hand (:class:`SimGripper`).

Widths in m (the opening between the pads), forces in N, times in s. A pinched cable link is held by a
friction-limited weld from the hand to the link (see the comment on the grasp constraint in the class); while it
holds, the link gets the held-link collision bits of :mod:`harnesspick.sim.collision_bits`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import mujoco
import numpy as np

from harnesspick.devices.interfaces import ArmSide
from harnesspick.sim.collision_bits import HARNESS_CONTYPE, HELD_CONAFFINITY, HELD_CONTYPE, ROBOT_CONTYPE
from harnesspick.sim.control_config import ControlConfig
from harnesspick.sim.engine import Simulation
from harnesspick.sim.robot_model import FINGER_JOINTS, GRASP_WELD, GRIPPER_ACTUATOR, HAND_BODY, RobotConfig


class SimGripper:
    """A simulated pneumatic parallel-jaw gripper implementing :class:`~harnesspick.devices.interfaces.Gripper`.

    Like the real two-valve gripper it has two commands, open and close: close squeezes with the configured
    grip force until the jaws block on an object (or meet), open drives to the full stroke.
    """

    def __init__(
        self, sim: Simulation, side: ArmSide, robot_cfg: RobotConfig | None = None, ctrl: ControlConfig | None = None
    ):
        self.sim = sim
        self.side = side
        self.robot_cfg = robot_cfg or RobotConfig()
        self.ctrl = ctrl or ControlConfig()
        m = sim.model
        self._act = m.actuator(GRIPPER_ACTUATOR[side]).id
        self._q = np.array([m.jnt_qposadr[m.joint(n).id] for n in FINGER_JOINTS[side]])
        self._v = np.array([m.jnt_dofadr[m.joint(n).id] for n in FINGER_JOINTS[side]])
        self._closed = False
        self._target = self.robot_cfg.gripper_stroke
        self.sim.data.ctrl[self._act] = self.width()
        # Friction-limited grasp constraint (see _attach).
        self._weld = m.equality(GRASP_WELD[side]).id
        self._hand = m.body(HAND_BODY[side]).id
        finger_bodies = [m.jnt_bodyid[m.joint(n).id] for n in FINGER_JOINTS[side]]
        self._pads = [set(np.flatnonzero(m.geom_bodyid == b).tolist()) for b in finger_bodies]
        self._pad_of = np.full(m.ngeom, -1, dtype=int)  # geom id -> 0 / 1 for the two pads' geoms, else -1
        for k, pad in enumerate(self._pads):
            self._pad_of[list(pad)] = k
        self._hand_geoms = np.flatnonzero(np.isin(m.geom_bodyid, [self._hand, *finger_bodies])
                                          & (m.geom_contype != 0)).tolist()
        mu = float(self.robot_cfg.pad_friction[0])
        self.max_hold_force = 2.0 * mu * self.robot_cfg.grip_force
        self.max_hold_torque = self.max_hold_force * self.robot_cfg.pad_half_width
        self.slipped = False
        self.pivoted = False
        self.held_body: int | None = None
        self._held_bits: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        sim.add_hook(self.ctrl.control_period, self._check_slip)

    # --- grasp constraint ------------------------------------------------------------------------------------
    # MuJoCo's soft contacts are mass-scaled: a 20 N squeeze on a 3 g cable link sinks the pads millimetres into it
    # and the pinched link squirts out or the solver diverges. So once the jaws block on a cable link, the grasp is
    # held by a weld from the hand to that link, limited like friction: it lets go (the part slips) as soon as the
    # load exceeds what the two pads can hold, 2 mu F_grip in force and 2 mu F_grip * (pad half width) in torque.
    # The pads keep squeezing, so a slipped part is still held or dropped by the contact physics.
    # While the constraint holds a link, that link makes no contacts with the robot (collision bits 8 / 3): the
    # constraint stands for the pads' grip, and pad contacts on a welded link only fight it (measured: a weld frozen
    # 1-2 mm off the jaws' mid-plane carried 15 N of the 20 N squeeze, tripped the slip limit on a 0.1 kg harness
    # and, released, shot the link out of the squeezed pads). The jaws then hold the width they blocked at.

    def _pad_contacts(self, harness_only: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last step's contacts of a pad: (pad 0 / 1, other geom, contact index) arrays. ``harness_only``:
        only those with harness geometry as it collides now (bit 1, not a robot geom; a held link, bits 8 / 3, is
        not)."""
        d, m = self.sim.data, self.sim.model
        if d.ncon == 0:
            empty = np.zeros(0, dtype=int)
            return empty, empty, empty
        g = d.contact.geom[: d.ncon]
        pads, others, idx = [], [], []
        for side in (0, 1):  # the pad may be either geom of the contact
            a, b = g[:, side], g[:, 1 - side]
            sel = self._pad_of[a] >= 0
            if harness_only:
                sel &= ((m.geom_contype[b] & HARNESS_CONTYPE) != 0) & ((m.geom_contype[b] & ROBOT_CONTYPE) == 0)
            pads.append(self._pad_of[a[sel]])
            others.append(b[sel])
            idx.append(np.flatnonzero(sel))
        return np.concatenate(pads), np.concatenate(others), np.concatenate(idx)

    def _pinched_body(self) -> int | None:
        m = self.sim.model
        touches: list[dict[int, int]] = [{}, {}]
        pads, others, _ = self._pad_contacts()
        for k, geom in zip(pads, others, strict=True):
            body = int(m.geom_bodyid[geom])
            touches[k][body] = touches[k].get(body, 0) + 1
        both = set(touches[0]) & set(touches[1])
        if both:
            return max(both, key=lambda b: touches[0][b] + touches[1][b])
        # A cable pinched across two adjacent links of one harness: take the one the pads touch most.
        m_root = self.sim.model.body_rootid
        if touches[0] and touches[1]:
            roots0 = {m_root[b] for b in touches[0]}
            common = [b for b in touches[1] if m_root[b] in roots0] + [b for b in touches[0]
                                                                        if m_root[b] in {m_root[x] for x in touches[1]}]
            if common:
                near = {**touches[0], **touches[1]}
                return max(common, key=cast("Callable[[int], int]", near.get))  # every b in common is in near
        return None

    def _attach(self) -> bool:
        body = self._pinched_body()
        if body is None:
            return False
        m, d = self.sim.model, self.sim.data
        p1, p2 = d.xpos[self._hand], d.xpos[body]
        r1 = d.xmat[self._hand].reshape(3, 3)
        # Hold the cable where the coupled jaws centre it: a parallel gripper pushes a pinched cable to its
        # mid-plane. A weld frozen off-centre fights the symmetric squeeze (measured: 15 N of the 20 N squeeze
        # carried by the weld, which then tripped the slip limit on a 0.1 kg harness).
        rel_pos = r1.T @ (p2 - p1) - np.array([0.0, self._cable_offset(r1, p1), 0.0])
        q1inv = np.empty(4)
        mujoco.mju_negQuat(q1inv, d.xquat[self._hand])
        rel = np.empty(4)
        mujoco.mju_mulQuat(rel, q1inv, d.xquat[body])
        m.eq_obj2id[self._weld] = body
        m.eq_type[self._weld] = mujoco.mjtEq.mjEQ_WELD
        m.eq_data[self._weld, :] = 0.0
        m.eq_data[self._weld, 3:6] = rel_pos
        m.eq_data[self._weld, 6:10] = rel
        m.eq_data[self._weld, 10] = 1.0
        d.eq_active[self._weld] = 1
        geoms = np.flatnonzero((m.geom_bodyid == body) & (m.geom_contype & HARNESS_CONTYPE).astype(bool))
        self._held_bits = (geoms, m.geom_contype[geoms].copy(), m.geom_conaffinity[geoms].copy())
        m.geom_contype[geoms] = HELD_CONTYPE
        m.geom_conaffinity[geoms] = HELD_CONAFFINITY
        self.held_body = body
        self.slipped = False
        self.pivoted = False
        return True

    def _pad_penetration(self) -> float:
        """Sum over the two pads of the deepest contact penetration (m) into the held link, before it was
        excluded from robot contacts (read from the contacts of the last step)."""
        pads, others, idx = self._pad_contacts(harness_only=False)  # the held link's bits changed since that step
        dist = self.sim.data.contact.dist[idx] if idx.size else np.zeros(0)
        on_held = self.sim.model.geom_bodyid[others] == self.held_body
        return sum(max(0.0, float(-dist[on_held & (pads == k)].min(initial=0.0))) for k in (0, 1))

    def _cable_offset(self, r_hand: np.ndarray, p_hand: np.ndarray) -> float:
        """Offset (m) of the pinched cable's centre line from the jaws' mid-plane along the closing axis (hand y):
        the midpoint of the two pads' mean contact points with harness geometry."""
        pads, _, idx = self._pad_contacts()
        if not ((pads == 0).any() and (pads == 1).any()):
            return 0.0
        y = (self.sim.data.contact.pos[idx] - p_hand) @ r_hand[:, 1]  # hand-frame y of each contact point
        return 0.5 * (float(y[pads == 0].mean()) + float(y[pads == 1].mean()))

    def _detach(self, *, now: bool = False) -> None:
        """Drop the grasp constraint. The released link touches the robot again once it is clear of the pads
        (checked every control period), or at once with ``now``: restoring contacts on a link still overlapping a
        pad would shoot it out."""
        self.sim.data.eq_active[self._weld] = 0
        if self.held_body is not None:  # let go: it must fall, not sleep where it hung
            self.sim.keep_awake(self.held_body)
        self.held_body = None
        if self._held_bits is not None and (now or self._clear_of_hand()):
            geoms, contype, conaffinity = self._held_bits
            self.sim.model.geom_contype[geoms] = contype
            self.sim.model.geom_conaffinity[geoms] = conaffinity
            self._held_bits = None

    def forget_grasp(self) -> None:
        """Drop any grasp constraint at once, without stepping, and restore the held link's contacts: for a scene that
        is being restored or reloaded, not for the policy (which uses :meth:`open`)."""
        self._detach(now=True)
        self.slipped = False
        self.pivoted = False

    def _clear_of_hand(self, margin: float = 0.0005) -> bool:
        """True if no formerly held geom is within ``margin`` of the hand or its fingers."""
        geoms = self._held_bits[0] if self._held_bits is not None else ()
        m, d = self.sim.model, self.sim.data
        return all(mujoco.mj_geomDistance(m, d, int(g), int(h), margin, None) >= margin
                   for g in geoms for h in self._hand_geoms)

    def _check_slip(self) -> None:
        """Friction limits of the grasp: too much torque and the part pivots between the pads (the weld becomes
        a pivot, ``connect``), too much force and it slides out (released)."""
        m, d = self.sim.model, self.sim.data
        if not d.eq_active[self._weld]:
            if self._held_bits is not None:  # released, not yet clear of the pads
                self._detach()
            return
        rows = np.flatnonzero((d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (d.efc_id == self._weld))
        if rows.size < 3:
            return
        f = d.efc_force[rows]
        if np.linalg.norm(f[:3]) > self.max_hold_force:
            self._detach()
            self.slipped = True
            if self._closed:  # the pads squeeze on whatever is left between them
                self._target = max(self.width() - 0.002, -0.005)
                d.ctrl[self._act] = self._target
        elif rows.size >= 6 and np.linalg.norm(f[3:6]) > self.max_hold_torque:
            relpos = m.eq_data[self._weld, 3:6].copy()
            m.eq_type[self._weld] = mujoco.mjtEq.mjEQ_CONNECT
            m.eq_data[self._weld, :] = 0.0
            m.eq_data[self._weld, 0:3] = relpos  # the held point, in the hand frame; body2's origin in its own
            self.pivoted = True

    def width(self) -> float:
        """Current opening between the pads (m)."""
        return float(self.sim.data.qpos[self._q].sum())

    def is_closed(self) -> bool:
        """True after close() (the valve state), until open()."""
        return self._closed

    def is_holding(self, min_width: float = 0.001) -> bool:
        """Closed and blocked by something at least ``min_width`` wide."""
        return self._closed and self.width() > min_width

    def command(self, closed: bool) -> None:
        """Switch the valve without waiting (the jaws then move on the next :meth:`_wait`)."""
        self._closed = closed
        self._target = -0.005 if closed else self.robot_cfg.gripper_stroke

    def _ramp(self, period: float) -> None:
        """Move the width setpoint toward the target at the jaw speed: a flow-controlled pneumatic cylinder
        moves at a set speed, not at the acceleration the full grip force would give the light fingers (a
        position servo clamped at the grip force slammed the jaws shut at over 3 m/s and kicked cables away)."""
        d = self.sim.data
        step = self.robot_cfg.gripper_close_speed * period
        d.ctrl[self._act] += float(np.clip(self._target - d.ctrl[self._act], -step, step))

    def open(self) -> None:
        """Open fully and wait until the jaws stop (or the timeout)."""
        self._detach()
        self.command(False)
        self._wait()

    def close(self) -> None:
        """Close with the grip force and wait until the jaws block on an object or meet (or the timeout)."""
        self.command(True)
        self._wait()

    def _wait(self) -> None:
        sim, c = self.sim, self.ctrl
        n_sub = max(1, int(round(c.control_period / sim.timestep)))
        period = n_sub * sim.timestep
        t, still = 0.0, 0
        while t < c.gripper_timeout:
            self._ramp(period)
            if self._closed and self.held_body is None:
                # Closing: look for a pinch every physics step; at 0.5 m/s the jaws travel 5 mm per control period,
                # which crushed a 6 mm cable before a once-per-period check saw both pads touch it.
                for _ in range(n_sub):
                    sim.step(1)
                    if self._attach():
                        # Pinched: the constraint holds the part; the jaws stay where the pads meet its surface
                        # (the width they blocked at, plus how far the soft pad contacts had sunk in).
                        self._target = self.width() + self._pad_penetration()
                        self.sim.data.ctrl[self._act] = self._target
                        break
            else:
                sim.step(n_sub)
            t += period
            rate = abs(float(sim.data.qvel[self._v].sum()))
            still = still + 1 if rate < c.gripper_settle_speed else 0
            ramped = abs(self.sim.data.ctrl[self._act] - self._target) < 1e-9  # full squeeze commanded
            if ramped and still >= 3 and t >= 3 * period:
                return

    def set_width(self, width: float) -> None:
        """Set the opening instantly (scene setup); the valve is set to open."""
        self._detach(now=True)
        w = float(np.clip(width, 0.0, self.robot_cfg.gripper_stroke))
        self.sim.data.qpos[self._q] = w / 2
        self.sim.data.qvel[self._v] = 0.0
        self._closed = False
        self._target = self.robot_cfg.gripper_stroke
        self.sim.data.ctrl[self._act] = w
