"""The whole-body balancer: shift the weight onto the left leg, lift the right foot a little, put
it down and come back onto both legs."""

import time

from _connect import report, session_from_args, stand_up

LEFT_WEIGHT = "Device/SubDeviceList/LFoot/FSR/TotalWeight/Sensor/Value"
RIGHT_WEIGHT = "Device/SubDeviceList/RFoot/FSR/TotalWeight/Sensor/Value"
ANGLE_Y = "Device/SubDeviceList/InertialSensor/AngleY/Sensor/Value"


def main(session):
    memory = session.service("ALMemory")
    motion, posture = stand_up(session)

    motion.wbEnable(True)
    motion.wbFootState("Fixed", "Legs")
    motion.wbEnableBalanceConstraint(True, "Legs")
    motion.wbGoToBalance("LLeg", 2.0)
    time.sleep(0.5)
    on_left = memory.getListData([LEFT_WEIGHT, RIGHT_WEIGHT])
    motion.wbFootState("Free", "RLeg")
    motion.angleInterpolationWithSpeed(["RHipPitch", "RKneePitch", "RAnklePitch"], [-0.75, 1.3, -0.55], 0.1)
    lifted = memory.getListData([LEFT_WEIGHT, RIGHT_WEIGHT])
    motion.angleInterpolationWithSpeed(["RHipPitch", "RKneePitch", "RAnklePitch"], [-0.45, 0.70, -0.35], 0.1)
    motion.wbFootState("Fixed", "Legs")
    motion.wbGoToBalance("Legs", 2.0)
    both = memory.getListData([LEFT_WEIGHT, RIGHT_WEIGHT])
    motion.wbEnable(False)
    tilt = memory.getData(ANGLE_Y)
    family = posture.getPostureFamily()
    motion.rest()
    report(on_left=on_left, lifted=lifted, both=both, tilt=tilt, family=family)


if __name__ == "__main__":
    main(session_from_args())
