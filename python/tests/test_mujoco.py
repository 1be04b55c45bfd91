"""MuJoCo as the plant (docs/physics.md): skipped when mujoco is not importable. A few simulated
seconds: the models' kinematics against pursuit's, the servos identified, the paper's case and a
pose case closed through MuJoCo."""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import pursuit  # noqa: E402
from pursuit import mujoco_plant as mp  # noqa: E402

Q_PAPER = [-0.8760580505981934, -0.7177979643958204, 1.1406893254305324]


def _site_pose(plant, q):
    plant.reset(q)
    d = plant.data
    return d.site_xpos[plant.site].copy(), d.site_xmat[plant.site].reshape(3, 3).copy()


@pytest.mark.parametrize("which", ["kr30-3", "ur5"])
def test_mujoco_kinematics_match_pursuit(which):
    if which == "kr30-3":
        plant = mp.Plant.kr30_3(transport=False)
        robot = pursuit.Robot.load("kr30-3")
    else:
        plant = mp.Plant.ur5()
        robot = pursuit.Robot.load(str(mp.MODELS / "ur5.urdf"), tip="tool0")
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, 6)
        p, r = _site_pose(plant, q)
        pose, _, _ = robot.kinematics(q)
        assert np.allclose(pose[:3, 3], p, atol=1e-9)
        assert np.allclose(pose[:3, :3], r, atol=1e-9)


def test_servo_steps_identify_the_designed_drive(tmp_path, cli):
    plant = mp.Plant.kr30_3()
    t, cmd, q = mp.excite(plant, Q_PAPER, "step", 0.01, 0.6)
    csv = tmp_path / "response.csv"
    mp.write_response(csv, t, cmd, q)
    out = cli("identify", csv, "--json").stdout
    import json

    v = json.loads(out)
    for j in v["joints"]:
        # designed T = 0.03 s, ζ = 0.6 (kp, kv from M_ii + armature at this q)
        assert abs(j["T"] / 0.03 - 1) < 0.1, v
        assert 0.5 < j["zeta"] < 0.75, v
    assert v["drive"]["model"] == "servo2"
    same = pursuit.identify(t, cmd, q)
    assert abs(same["drive"]["T"] - v["drive"]["T"]) < 1e-6


def test_paper_case_settles_on_mujoco():
    scen = """
[robot]
preset = "kr30-3-transport"
[target]
position = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]
[initial]
offset = [0.0, 0.0, 0.8]
[controller]
xi = 0.8
period = 0.004
hold = "position"
lambda = { mode = "adaptive", min = 2.4, max = 6.0, rate = 80.0, initial = 6.0 }
[drive]
model = "servo2"
T = 0.03
zeta = 0.6
[limits]
enforce = false
[sim]
duration = 2.5
step = 0.0005
"""
    res = mp.pursue(mp.Plant.kr30_3(), pursuit.Robot.load("kr30-3-transport"),
                    pursuit.Controller(scenario=scen), mp.paper_target, Q_PAPER, 2.5)
    s = res["summary"]
    assert s["settle_time_s"] is not None and s["settle_time_s"] < 1.5, s
    assert s["rms_error_after_settle_m"] < 0.005, s
    assert s["max_torque_fraction"] <= 1.0 + 1e-9


@pytest.mark.parametrize("case", ["ur5_pose_case", "kr30_pose_case"])
def test_pose_cases_converge(case):
    import pathlib
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "examples"))
    import mujoco_study

    s = getattr(mujoco_study, case)(duration=1.5)["summary"]
    assert s["final_error_m"] < 1e-3, s
    assert s["orientation_final_error_rad"] < 1e-2, s
    assert s["max_torque_fraction"] <= 1.0 + 1e-9, s


def test_coupled_servo_modes_are_slower_than_each_joint_alone():
    # Each servo is tuned for T = 0.03 s on its own inertia M_ii; the A2-A3 inertia coupling
    # splits the pair into a slower and a faster mode (docs/physics.md).
    modes = mp.Plant.kr30_3().servo_modes(Q_PAPER)
    assert len(modes) == 3
    t_slow, z_slow = modes[0]
    assert 0.034 < t_slow < 0.042 and 0.4 < z_slow < 0.6, modes
