"""The Python package against the command line: the same numbers."""

import csv
import io
import json
import math

import numpy as np
import pytest

import pursuit

ROBOTS = [
    ("kr30-3", None),
    ("kr30-3-transport", None),
    ("tests/data/pinocchio/ur5_robot.urdf", "tool0"),
    ("tests/data/pinocchio/panda.urdf", "panda_hand_tcp"),
]


@pytest.mark.parametrize("spec,tip", ROBOTS)
def test_kinematics_equal_the_cli(cli, root, spec, tip):
    path = spec if not spec.startswith("tests/") else str(root / spec)
    robot = pursuit.Robot.load(path, tip=tip)
    rng = np.random.default_rng(3)
    tip_args = ["--tip", tip] if tip else []
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, robot.dof)
        qd = rng.uniform(-1.0, 1.0, robot.dof)
        out = cli(
            "kinematics", path, *tip_args,
            "--q=" + ",".join(repr(float(x)) for x in q),
            "--qd=" + ",".join(repr(float(x)) for x in qd), "--json",
        )
        ref = json.loads(out.stdout)
        pose, J, Jd = robot.kinematics(q, qd)
        assert pose.shape == (4, 4) and J.shape == (6, robot.dof) and Jd.shape == (6, robot.dof)
        np.testing.assert_allclose(pose, np.array(ref["pose"]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(J, np.array(ref["jacobian"]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(Jd, np.array(ref["jacobian_dot"]), rtol=0, atol=1e-12)


def test_robot_properties_and_errors(root):
    r = pursuit.Robot.load("kr30-3")
    assert r.dof == 6 and r.joint_names == ["a1", "a2", "a3", "a4", "a5", "a6"]
    lim = r.limits
    assert lim["position"].shape == (6, 2) and np.all(lim["position"][:, 0] < lim["position"][:, 1])
    assert lim["velocity"].shape == (6,) and np.all(lim["velocity"] > 0)
    locked = pursuit.Robot.load("kr30-3", lock={"a4": 0.0})
    assert locked.dof == 5
    with pytest.raises(pursuit.Error, match="unknown robot 'kr99'"):
        pursuit.Robot.load("kr99")
    with pytest.raises(ValueError):
        pursuit.Robot.load(str(root / "tests/data/pinocchio/ur5_robot.urdf"), tip="nope")
    with pytest.raises(pursuit.Error, match="q: expected 6 values, got 2"):
        r.kinematics([0.0, 1.0])
    with pytest.raises(pursuit.Error, match="not finite"):
        r.kinematics([0.0, 1.0, 0.0, 0.0, float("nan"), 0.0])


def _csv_columns(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    return {
        name: np.array([float(r[k]) if r[k] != "" else math.nan for r in body])
        for k, name in enumerate(header)
    }


@pytest.mark.parametrize(
    "scenario", ["paper.toml", "kr30_wrist_singularity.toml", "measured.toml"]
)
def test_run_equals_the_cli_bit_for_bit(cli, root, tmp_path, scenario):
    path = root / "examples" / "scenarios" / scenario
    cli("run", path, "--out", tmp_path)
    ref = json.loads((tmp_path / "summary.json").read_text())
    res = pursuit.run(path)
    ref.pop("wall_time_s")
    got = dict(res.summary)
    got.pop("wall_time_s")
    assert got == ref
    trace = _csv_columns(tmp_path / "trace.csv")
    assert list(res.trace) == list(trace)
    for name, col in trace.items():
        np.testing.assert_array_equal(res.trace[name], col, err_msg=name)
    # TOML text works too, and gives the same run.
    again = pursuit.run(path.read_text())
    assert again.summary["final_error_m"] == res.summary["final_error_m"]


def test_run_errors_carry_the_cli_line(cli, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[robot]\npreset = "kr30-3"\n[target]\nposition = ["1", "0", "x"]\n')
    p = cli("run", bad, "--out", tmp_path / "o", check=False)
    assert p.returncode == 2
    with pytest.raises(pursuit.Error) as e:
        pursuit.run(bad)
    assert str(e.value) in p.stderr


@pytest.mark.parametrize(
    "args,kw",
    [
        (["--T", "0.018", "--zeta", "0.55", "--xi", "0.8"], dict(T=0.018, zeta=0.55, xi=0.8)),
        (
            ["--T", "0.036", "--zeta", "0.55", "--period", "0.004", "--delay", "1", "--settle-time", "1.0"],
            dict(T=0.036, zeta=0.55, period=0.004, delay=1, settle_time=1.0),
        ),
        (
            ["--T", "0.01,0.02", "--zeta", "0.6,0.5", "--period", "0.012", "--delay", "1", "--hold", "position"],
            dict(T=[0.01, 0.02], zeta=[0.6, 0.5], period=0.012, delay=1, hold="position"),
        ),
    ],
)
def test_tune_equals_the_cli(cli, args, kw):
    ref = json.loads(cli("tune", *args, "--json").stdout)
    assert pursuit.tune(**kw) == ref


def test_tune_errors():
    with pytest.raises(pursuit.Error, match="zeta"):
        pursuit.tune([0.01, 0.02], [0.5, 0.5, 0.5])


def test_controller_steps_to_a_static_target():
    robot = pursuit.Robot.load("kr30-3-transport")
    c = pursuit.Controller(robot, lam=10.0, xi=0.8, period=0.004)
    q = np.array([0.0, -1.2, 1.2])
    c.reset(q)
    pose, _, _ = robot.kinematics(q)
    target = pose[:3, 3] + np.array([0.05, -0.03, 0.02])
    qd = np.zeros(3)
    for _ in range(1000):
        out = c.step(q, qd, target)
        q, qd = out["q"], out["qd"]  # an ideal robot follows the program
        assert out["status"] in ("ok", "saturated", "near_singular")
    pose, _, _ = robot.kinematics(q)
    assert np.linalg.norm(pose[:3, 3] - target) < 1e-4
    with pytest.raises(pursuit.Error, match="q: expected 3 values"):
        c.step([0.0], qd, target)
    with pytest.raises(pursuit.Error, match="task"):
        pursuit.Controller(robot, task="joint")


def test_controller_from_a_scenario_on_measurements(root):
    c = pursuit.Controller(scenario=str(root / "examples/scenarios/measured.toml"))
    robot_q = np.array(c.step_estimated(0.0, np.zeros(c.dof), np.zeros(c.dof))["q"])
    phases = set()
    for k in range(400):
        t = k * c.period
        if k % 8 == 0:  # a 31 Hz camera, no latency
            p = np.array([0.25 * math.sin(0.5 * t) + 1.25, -0.3 * t + 1.5, 0.3])
            assert c.measure(t, p) in ("initialised", "accepted")
        out = c.step_estimated(t, robot_q, np.zeros(c.dof))
        phases.add(out["phase"])
    assert "tracking" in phases
    assert out["estimate"].shape == (3,)


def test_sweep_local_equals_the_cli(cli, root, tmp_path):
    spec = root / "python" / "tests" / "data" / "small_sweep.toml"
    cli("sweep", spec, "--out", tmp_path, "--quiet")
    ref = (tmp_path / "results.csv").read_text()
    one = pursuit.sweep(spec, threads=1)
    two = pursuit.sweep(spec, threads=2)
    assert one.csv == ref and two.csv == ref
    assert len(one) == 6
    assert list(one.columns["controller.lambda.max"]) == [14.0] * 3 + [21.0] * 3
    with pytest.raises(pursuit.Error, match="executor"):
        pursuit.sweep(spec, executor="spark")


def test_identify_recovers_a_step_response():
    # A second-order drive T = 0.03 s, ζ = 0.6, 2 samples late, simulated finely (semi-implicit
    # Euler at 10 µs), sampled at 4 ms, on a setpoint held between samples.
    dt, T, z, k = 0.004, 0.03, 0.6, 2
    t = np.arange(0, 1.0 + 1e-9, dt)
    cmd = np.where(t >= 0.1, 0.1, 0.0)
    y, v, q = 0.0, 0.0, []
    h = 1e-5
    for i, ti in enumerate(t):
        q.append(y)
        u = cmd[max(i - k, 0)]
        for _ in range(int(round(dt / h))):
            v += h * ((u - y) / T**2 - 2 * z * v / T)
            y += h * v
    r = pursuit.identify(t, cmd, np.array(q))
    j = r["joints"][0]
    assert abs(j["T"] / T - 1) < 0.05, r
    assert abs(j["zeta"] / z - 1) < 0.05, r
    assert abs(j["delay_s"] - k * dt) <= dt + 1e-12, r
    assert r["drive"] == {"model": "servo2", "T": j["T"], "zeta": j["zeta"]}
    with pytest.raises(pursuit.Error, match="no excitation"):
        pursuit.identify(t, np.zeros_like(t), np.zeros_like(t))


def test_controller_command_is_the_compensated_program(root):
    """`[drive] compensate` in the scenario: out["command"] is the program through the inverse
    servo model, q + 2ζT·q̇ + T²·q̈ (T = 0.018 s, ζ = 0.55); without it, the program itself."""
    plain = pursuit.Controller(scenario=str(root / "examples/scenarios/measured.toml"))
    dc = pursuit.Controller(scenario=str(root / "examples/scenarios/measured_compensated.toml"))
    for c, compensated in ((plain, False), (dc, True)):
        q = np.array(c.step_estimated(0.0, np.zeros(c.dof), np.zeros(c.dof))["q"])
        moved = False
        for k in range(200):
            t = k * c.period
            if k % 8 == 0:
                c.measure(t, np.array([0.25 * math.sin(0.5 * t) + 1.25, -0.3 * t + 1.5, 0.3]))
            out = c.step_estimated(t, q, np.zeros(c.dof))
            want = out["q"]
            if compensated:
                want = out["q"] + 2 * 0.55 * 0.018 * out["qd"] + 0.018**2 * out["qdd"]
            np.testing.assert_allclose(out["command"], want, rtol=0, atol=1e-12)
            moved |= bool(np.any(out["qdd"] != 0.0))
            q = np.array(out["q"])
        assert moved


def test_controller_program_feedback_matches_the_offline_run(root, tmp_path):
    """A `feedback = "program"` scenario stepped from Python on its own estimate follows the
    same law as `pursuit run`: the estimate's lead is the drives' 2ζT there too (0 with
    `[drive] compensate`). The two scenarios below differ only in `compensate`, which in Python
    shapes `"command"` alone: their programs differ by the lead (with the lead ignored, as
    before, they were identical)."""
    text = (root / "examples/scenarios/measured_compensated.toml").read_text()
    lagged = tmp_path / "lagged.toml"
    lagged.write_text(text.replace("compensate = true\n", ""))
    outs = []
    for path in (lagged, root / "examples/scenarios/measured_compensated.toml"):
        c = pursuit.Controller(scenario=str(path))
        q = np.array(c.step_estimated(0.0, np.zeros(c.dof), np.zeros(c.dof))["q"])
        for k in range(150):
            t = k * c.period
            if k % 8 == 0:
                c.measure(t, np.array([0.25 * math.sin(0.5 * t) + 1.25, -0.3 * t + 1.5, 0.3]))
            out = c.step_estimated(t, q, np.zeros(c.dof))
            q = np.array(out["q"])
        outs.append(q)
    assert np.max(np.abs(outs[0] - outs[1])) > 1e-6
