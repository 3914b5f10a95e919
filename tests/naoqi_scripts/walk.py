"""Walking: moveTo half a metre forward, a velocity walk, and the robot position in the world."""

import time

from _connect import report, session_from_args, stand_up


def main(session):
    motion, posture = stand_up(session)
    try:
        motion.moveInit()
    except RuntimeError as error:  # a robot that cannot walk says why
        report(refused=str(error), family=posture.getPostureFamily())
        motion.rest()
        return
    start = motion.getRobotPosition(False)
    motion.moveTo(0.5, 0.0, 0.0)  # blocking
    after_move_to = motion.getRobotPosition(False)
    motion.moveTo(0.0, 0.0, 1.5708)  # a quarter turn on the spot
    after_turn = motion.getRobotPosition(False)
    motion.moveToward(1.0, 0.0, 0.0)  # full speed ahead (non-blocking)
    time.sleep(0.5)
    velocity = motion.getRobotVelocity()
    active = motion.moveIsActive()
    motion.stopMove()
    stopped = motion.moveIsActive()
    motion.move(0.05, 0.0, 0.0, [["MaxStepX", 0.06]])
    time.sleep(0.2)
    motion.stopMove()
    motion.waitUntilMoveIsFinished()
    motion.rest()
    report(
        start=start,
        after_move_to=after_move_to,
        after_turn=after_turn,
        velocity=velocity,
        active=active,
        stopped=stopped,
        refused=None,
    )


if __name__ == "__main__":
    main(session_from_args())
