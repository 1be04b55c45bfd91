"""Call overhead of the Python bindings: `Robot.kinematics` (FK + J + J̇) and `Controller.step`
on the UR5, per call, median of repeated batches (docs/python.md has the figures).

    python python/examples/bench.py
"""

import pathlib
import statistics
import time

import numpy as np

import pursuit

ROOT = pathlib.Path(__file__).resolve().parents[2]


def per_call(f, n=20000, batches=7):
    times = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        times.append((time.perf_counter() - t0) / n)
    return statistics.median(times)


def main():
    ur5 = pursuit.Robot.load(str(ROOT / "tests/data/pinocchio/ur5_robot.urdf"), tip="tool0")
    q = np.array([0.1, -1.2, 1.3, -0.4, 0.5, -0.6])
    qd = np.array([0.3, -0.2, 0.1, 0.4, -0.5, 0.2])
    k = per_call(lambda: ur5.kinematics(q, qd))
    c = pursuit.Controller(ur5, task="pose", lam=12.0)
    c.reset(q)
    pose, _, _ = ur5.kinematics(q)
    p = pose[:3, 3] + 0.01
    R = pose[:3, :3]
    v = np.zeros(3)
    s = per_call(lambda: c.step(q, qd, p, v, v, R, v, v))
    print(f"UR5 Robot.kinematics(q, qd): {k * 1e6:.2f} us per call")
    print(f"UR5 Controller.step (6-D pose task, fixed lambda): {s * 1e6:.2f} us per call")


if __name__ == "__main__":
    main()
