"""MediaPipe's metric scale: does the body's size follow the person's size in the image?

    .venv/bin/python bench/camera_scale.py [--write]

The astronaut photo (``skimage.data.astronaut()``, Eileen Collins) at 100 %, 70 % and 50 % of its
size, centred on the same 512 x 512 grey canvas (as if she stood further from the camera); for each,
MediaPipe's world landmarks give her shoulder width, the ears' distance and neck to mid-hips [m].
If the scale came from the image these would shrink to 70 % and 50 %. ``--write`` leaves
bench/results/camera_scale.{json,md}.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import figures  # noqa: E402  (bench/figures.py: --write)

from naoteleop.sources.camera import landmarks as lm  # noqa: E402  (after the path set-up)
from naoteleop.sources.camera.capture import cv2_module  # noqa: E402
from naoteleop.sources.camera.demo_video import photo  # noqa: E402
from naoteleop.sources.camera.pose import PoseEstimator  # noqa: E402

SCALES = (1.0, 0.7, 0.5)
MEASURES = {
    "shoulder width": ("left_shoulder", "right_shoulder"),
    "ear to ear": ("mp_left_ear", "mp_right_ear"),
    "neck to mid-hips": ("neck", "pelvis"),
}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args()
    started = figures.now()
    cv2 = cv2_module()
    image = photo("astronaut")
    rows: dict[str, dict[str, float]] = {}
    with PoseEstimator(static_image_mode=True) as pose:
        for s in SCALES:
            small = cv2.resize(image, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
            canvas = np.full((512, 512, 3), 128, np.uint8)
            h, w = small.shape[:2]
            canvas[(512 - h) // 2 : (512 - h) // 2 + h, (512 - w) // 2 : (512 - w) // 2 + w] = small
            result = pose.process(canvas)
            if result is None:
                continue
            p, _ = lm.landmarks_to_joints(result.world, result.visibility)
            at = {n: p[i] for i, n in enumerate(lm.JOINT_NAMES)}
            rows[f"{s:.0%}"] = {k: float(np.linalg.norm(at[a] - at[b])) for k, (a, b) in MEASURES.items()}
    md = (
        "MediaPipe world landmarks of the astronaut photo at three sizes on one canvas [m]:\n\n"
        "| image size | " + " | ".join(MEASURES) + " |\n|---|" + "---:|" * len(MEASURES) + "\n"
        + "".join(f"| {k} | " + " | ".join(f"{v[m]:.3f}" for m in MEASURES) + " |\n" for k, v in rows.items())
    )  # fmt: skip
    print(md)
    if args.write:
        figures.write("camera_scale", {"rows": rows}, md, started=started)


if __name__ == "__main__":
    main()
