"""Argument forms of a teleoperation script: a list per joint for angleInterpolationWithSpeed, a
scalar for a chain, the deprecated getJointNames, errors as one line, a method not served."""

from _connect import report, session_from_args


def main(session):
    motion = session.service("ALMotion")
    motion.wakeUp()
    names = motion.getJointNames("Body")
    body = motion.getAngles("Body", False)
    wanted = [[a] for a in body]  # one list per joint, as a Kinect teleoperation script sends them
    i = names.index("RShoulderPitch")
    wanted[i] = [0.5]
    motion.angleInterpolationWithSpeed("Body", wanted, 0.3)
    shoulder = motion.getAngles("RShoulderPitch", True)[0]
    motion.setStiffnesses("Head", 0.8)  # a scalar for a chain
    head = motion.getStiffnesses("Head")
    errors = {}
    for label, call in (
        ("bad_joint", lambda: motion.setAngles("RShoulderPinch", 0.1, 0.1)),
        ("bad_speed", lambda: motion.setAngles("HeadYaw", 0.1, 2.0)),
        ("not_served", lambda: motion.setFootSteps(["LLeg"], [[0.05, 0.1, 0.0]], [0.6], False)),
    ):
        try:
            call()
            errors[label] = None
        except RuntimeError as error:
            errors[label] = str(error)
    summary = motion.getSummary()
    motion.rest()
    report(shoulder=shoulder, head=head, errors=errors, summary=summary)


if __name__ == "__main__":
    main(session_from_args())
