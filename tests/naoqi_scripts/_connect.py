"""The connection line every script shares: ``--url tcp://IP:PORT`` (a real NAO: tcp://<ip>:9559)."""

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


def report(**observed: object) -> None:
    print(json.dumps(observed))
