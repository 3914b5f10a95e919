"""Postures: every predefined posture in turn (as a posture demo does), from StandInit."""

from _connect import report, session_from_args


def main(session):
    motion = session.service("ALMotion")
    posture = session.service("ALRobotPosture")
    before = {"posture": posture.getPosture(), "awake": motion.robotIsWakeUp()}
    motion.wakeUp()
    woken = posture.getPosture()
    results = {}
    for name in posture.getPostureList():
        ok = posture.goToPosture(name, 0.8)
        results[name] = {
            "ok": ok,
            "posture": posture.getPosture(),
            "family": posture.getPostureFamily(),
            "angles": motion.getAngles("Body", True),
        }
        if not ok:  # a robot that fell or did not get there: back to the rest posture and stop
            break
        posture.goToPosture("StandInit", 0.8)
    unknown = posture.goToPosture("Handstand", 0.8)
    motion.rest()
    report(
        before=before,
        woken=woken,
        results=results,
        unknown=unknown,
        names=motion.getBodyNames("Body"),
        families=posture.getPostureFamilyList(),
        rested=posture.getPosture(),
    )


if __name__ == "__main__":
    main(session_from_args())
