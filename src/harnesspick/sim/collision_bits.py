"""Collision bits of the simulated cell (MuJoCo ``contype`` / ``conaffinity``), project-wide, in one place.

MuJoCo checks a geom pair when ``contype1 & conaffinity2`` or ``contype2 & conaffinity1`` is non-zero. The groups:

==================  =======  ===========  =========================================================================
geoms               contype  conaffinity  collide with
==================  =======  ===========  =========================================================================
harness             1        1            harnesses, environment, robot, held links
environment         2        1            harnesses, robot, held links (not itself)
robot, left arm     4 | 16   3            harnesses, environment, right arm (not itself, the chest or the body)
robot, right arm    4        3 | 16       harnesses, environment, left arm (not itself, the chest or the body)
robot, body/chest   4        3            harnesses, environment (not the arms)
held link           8        3            harnesses, environment (not the robot, not the other hand's held link)
==================  =======  ===========  =========================================================================

So the robot touches harnesses and the environment but never itself; a link held by a grasp constraint
(:class:`~harnesspick.sim.gripper.SimGripper`) gets 8 / 3 (touches harnesses and the environment, not the robot). The
two arms touch each other: left-arm geoms add ``ARM_CONTACT_BIT`` (16) to their contype, right-arm geoms to their
conaffinity, so a hand-over that brings the hands together pushes them apart physically (and shows on the right
wrist sensor) instead of passing through; an arm still never collides with itself or the chest in the physics (the
IK's self-collision limit, ``sim.self_collision``, keeps those apart). Geoms with 0 / 0 collide with nothing (the
pedestal and waist column unless ``RobotConfig.pedestal_collides``, a bin's drop walls while switched off).
"""

from __future__ import annotations

HARNESS_CONTYPE = 1
HARNESS_CONAFFINITY = 1
ENV_CONTYPE = 2
ENV_CONAFFINITY = 1
ROBOT_CONTYPE = 4
ROBOT_CONAFFINITY = 3
HELD_CONTYPE = 8
ARM_CONTACT_BIT = 16
"""Left-arm contype | this and right-arm conaffinity | this: the two arms collide, neither with itself."""
HELD_CONAFFINITY = 1 | ENV_CONTYPE
"""Collision bits of a cable link while a grasp constraint holds it: it still touches harnesses and the
environment, but no robot geometry (the constraint stands for the pads' grip; see ``gripper.SimGripper``)."""
