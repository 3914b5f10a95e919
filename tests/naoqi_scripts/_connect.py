"""What every script shares: the connection line ``--url tcp://IP:PORT`` (a real NAO:
tcp://<ip>:9559), standing up, and the one JSON line of what was observed."""

import argparse
import json
import sys

import qi


def session_from_args() -> qi.Session:
    parser = argparse.ArgumentParser()
    parser.add_argument("--url", default="tcp://127.0.0.1:9559", help="the robot: tcp://IP:PORT")
    args = parser.parse_args()
    session = qi.Session()
    try:
        session.connect(args.url)
    except RuntimeError:
        print("Can't connect to NAOqi at " + args.url)
        sys.exit(1)
    return session


def stand_up(session: qi.Session) -> tuple[object, object]:
    """ALMotion and ALRobotPosture, after waking the robot up and going to StandInit (how most of
    the scripts start)."""
    motion = session.service("ALMotion")
    posture = session.service("ALRobotPosture")
    motion.wakeUp()
    posture.goToPosture("StandInit", 0.5)
    return motion, posture


def report(**observed: object) -> None:
    print(json.dumps(observed))
