"""Cartesian control: move the right hand with positionInterpolations (blocking), then with
setPositions (non-blocking), and read it back with getPosition / getTransform."""

import time

from _connect import report, session_from_args, stand_up

FRAME_TORSO = 0
FRAME_ROBOT = 2
AXIS_MASK_VEL = 7  # x, y, z


def main(session):
    motion, _ = stand_up(session)

    start = motion.getPosition("RArm", FRAME_TORSO, False)
    # up 5 cm and forward 5 cm in 1 s, then back in 1 s more
    up = list(start)
    up[0] += 0.05
    up[2] += 0.05
    motion.positionInterpolations(["RArm"], FRAME_TORSO, [[up, start]], [AXIS_MASK_VEL], [[1.0, 2.0]])
    back = motion.getPosition("RArm", FRAME_TORSO, True)

    target = list(start)
    target[2] += 0.06
    motion.setPositions("RArm", FRAME_TORSO, target, 0.3, AXIS_MASK_VEL)  # returns at once
    reached = None
    for _ in range(300):
        now = motion.getPosition("RArm", FRAME_TORSO, True)
        if sum((a - b) ** 2 for a, b in zip(now[:3], target[:3], strict=True)) ** 0.5 < 0.002:
            reached = now
            break
        time.sleep(0.02)
    final = motion.getPosition("RArm", FRAME_TORSO, True)
    transform = motion.getTransform("RArm", FRAME_TORSO, True)
    in_robot = motion.getPosition("RArm", FRAME_ROBOT, True)
    torso_in_robot = motion.getPosition("Torso", FRAME_ROBOT, True)
    motion.rest()
    report(
        start=start,
        back=back,
        target=target,
        reached=reached is not None,
        final=final,
        transform=transform,
        in_robot=in_robot,
        torso_in_robot=torso_in_robot,
    )


if __name__ == "__main__":
    main(session_from_args())
