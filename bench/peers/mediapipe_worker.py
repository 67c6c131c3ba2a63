"""MediaPipe's face mesh with irises (refine_landmarks: the one-pass attention mesh, 478 points)
on frames decoded up front, one process pinned to one CPU. Runs in bench/.venv-peers, never in
gazelink's own environment, so it imports nothing of gazelink.

    python mediapipe_worker.py FRAMES.npy OUT.json --cpu N [--passes 2]

Writes per-frame wall and process CPU times (ns, the last pass; BGR→RGB conversion included, since a camera read
through OpenCV gives BGR) and both iris centres in image pixels (subject's right = landmark 468,
left = 473; NaN where no face was found).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import cv2
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("frames")
    ap.add_argument("out")
    ap.add_argument("--cpu", type=int, required=True)
    ap.add_argument("--passes", type=int, default=2)
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.cpu})
    import mediapipe as mp

    frames = list(np.load(args.frames))
    h, w = frames[0].shape[:2]
    mesh = mp.solutions.face_mesh.FaceMesh(static_image_mode=False, max_num_faces=1, refine_landmarks=True,
                                           min_detection_confidence=0.5, min_tracking_confidence=0.5)
    for _ in range(args.passes):
        times, cpu, irises = [], [], []
        for frame in frames:
            c0, t0 = time.process_time_ns(), time.perf_counter_ns()
            result = mesh.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
            times.append(time.perf_counter_ns() - t0)
            cpu.append(time.process_time_ns() - c0)  # every thread's CPU time: steadier on a shared VM
            if result.multi_face_landmarks:
                lm = result.multi_face_landmarks[0].landmark
                irises.append([[lm[468].x * w, lm[468].y * h], [lm[473].x * w, lm[473].y * h]])
            else:
                irises.append([[float("nan")] * 2] * 2)
    mesh.close()
    with open(args.out, "w") as f:
        json.dump({"tool": f"mediapipe {mp.__version__} face_mesh refine_landmarks", "times_ns": times, "cpu_ns": cpu,
                   "irises": irises}, f)


if __name__ == "__main__":
    main()
