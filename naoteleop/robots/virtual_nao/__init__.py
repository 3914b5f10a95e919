"""A virtual NAO served over the NAOqi protocol (libqi), to try a setup before plugging in a robot.

:class:`VirtualNao` registers ``ALMotion``, ``ALMemory``, ``ALRobotPosture`` and
``ALAutonomousLife`` in a standalone qi session, with NAOqi 2.8's method names and argument lists
(the README's method table lists what is served and how), backed by the kinematic NAO
(:class:`~naoteleop.robots.kinematic.KinematicRobot`) or, with ``physics=True``, the MuJoCo NAO.
A background thread advances it in 10 ms steps, in real time (or ``speedup`` times faster):

* it starts as a NAO does: resting in Crouch, stiffness 0, autonomous life ``"solitary"``, and
  stays there (a joint with stiffness 0 holds its last command, so the MuJoCo NAO does not sag);
  ``wakeUp`` turns the stiffness on and stands a crouched robot up to StandInit through a posture
  interpolation; ``rest`` goes back to Crouch and turns the stiffness off;
* ALMotion's command angle of each stiff joint moves toward its target at the joint's velocity
  limit times the ``fractionMaxSpeed`` of the last call (``setAngles`` is non-blocking, as in
  NAOqi); a joint with stiffness 0 ignores commands; the backend follows the command angles;
* the Cartesian calls are answered by naoteleop's own kinematics and matrix IK
  (:mod:`.cartesian`), the whole-body balancer by naoteleop's balance (:mod:`.wholebody`), the
  walk moves the kinematic NAO's base at NAO's walk speeds (:mod:`.locomotion`); postures are
  NAO's eight predefined ones and ``goToPosture`` says whether the robot got there
  (:mod:`.postures`); ALMemory serves the inertial unit, the foot pressure sensors and the joint
  keys (:mod:`.memory`);
* every failure answers with one NAOqi-style line (``"ALMotion.setAngles: ..."``), and a
  documented method that is not served answers ``"... is not available in the virtual NAO"``.

Names can be a joint, a chain (``"Head"``, ``"LArm"``, ``"LLeg"``, ``"RLeg"``, ``"RArm"``),
``"Body"``, or a list of those, as in NAOqi. Angles outside the joint limits are clipped, as the
real robot does, and counted (:attr:`VirtualNao.limit_violations`) so that tests can assert that a
client never sent one; non-finite angles are refused with an error. Every call is logged in
:attr:`VirtualNao.calls` with its arrival time (``time.perf_counter_ns``).

It listens on loopback only unless ``allow_remote=True``.
"""

from __future__ import annotations

from naoteleop.robots.virtual_nao.cartesian import FRAME_ROBOT, FRAME_TORSO, FRAME_WORLD
from naoteleop.robots.virtual_nao.core import RATE_HZ, Call, LimitViolation
from naoteleop.robots.virtual_nao.postures import POSTURE_FAMILY, POSTURES, PREDEFINED
from naoteleop.robots.virtual_nao.server import SERVICES, VirtualNao, serve

__all__ = [
    "FRAME_ROBOT",
    "FRAME_TORSO",
    "FRAME_WORLD",
    "POSTURES",
    "POSTURE_FAMILY",
    "PREDEFINED",
    "RATE_HZ",
    "SERVICES",
    "Call",
    "LimitViolation",
    "VirtualNao",
    "serve",
]
