"""Sensors: the inertial unit, the foot pressure sensors and the joint keys of ALMemory."""

from _connect import report, session_from_args, stand_up

INERTIAL = "Device/SubDeviceList/InertialSensor/{}/Sensor/Value"
NAMES = ["AngleX", "AngleY", "AngleZ", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ"]
FSR = [
    f"Device/SubDeviceList/{side}Foot/FSR/{s}/Sensor/Value"
    for side in "LR"
    for s in ("FrontLeft", "FrontRight", "RearLeft", "RearRight")
]


def main(session):
    memory = session.service("ALMemory")
    motion, _ = stand_up(session)
    inertial = dict(zip(NAMES, memory.getListData([INERTIAL.format(n) for n in NAMES]), strict=True))
    fsr = memory.getListData(FSR)
    total = [memory.getData(f"Device/SubDeviceList/{s}Foot/FSR/TotalWeight/Sensor/Value") for s in "LR"]
    elbow_sensor = memory.getData("Device/SubDeviceList/RElbowRoll/Position/Sensor/Value")
    elbow_angle = motion.getAngles("RElbowRoll", True)[0]
    stiffness = memory.getData("Device/SubDeviceList/RElbowRoll/Hardness/Actuator/Value")
    listed = memory.getDataList("InertialSensor")
    try:
        memory.getData("Device/SubDeviceList/NoSuchSensor/Sensor/Value")
        missing = None
    except RuntimeError as error:
        missing = str(error)
    motion.rest()
    report(
        inertial=inertial,
        fsr=fsr,
        total=total,
        elbow_sensor=elbow_sensor,
        elbow_angle=elbow_angle,
        stiffness=stiffness,
        listed=listed,
        missing=missing,
    )


if __name__ == "__main__":
    main(session_from_args())
