"""The controller stepped from your own loop: here a target on a conveyor seen by a 30 Hz
camera, the robot an ideal one that follows the position program (replace both with your
simulator or robot driver).

    python python/examples/controller_loop.py
"""

import numpy as np

import pursuit

robot = pursuit.Robot.load("kr30-3-transport")
c = pursuit.Controller(robot, lam=12.0, xi=0.8, period=0.004)
q = np.array([0.0, -1.2, 1.4])
qd = np.zeros(3)
c.reset(q)
rng = np.random.default_rng(1)
for k in range(1500):
    t = k * c.period
    if k % 8 == 0:  # a camera frame: the part on the belt, 1 mm noise
        part = np.array([1.3, -0.4 + 0.25 * t, 0.3])
        c.measure(t, part + rng.normal(0.0, 0.001, 3))
    out = c.step_estimated(t, q, qd)
    q, qd = out["q"], out["qd"]  # an ideal robot follows the program
pose, _, _ = robot.kinematics(q)
part = np.array([1.3, -0.4 + 0.25 * t, 0.3])
print(f"after {t:.1f} s: phase {out['phase']}, tool error {np.linalg.norm(pose[:3, 3] - part) * 1e3:.2f} mm")
