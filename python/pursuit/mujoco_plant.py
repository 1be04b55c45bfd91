"""MuJoCo as the plant: pursuit's controller steering rigid-body dynamics under joint servos.

The robots (``python/pursuit/models/``): the KUKA KR 30-3 (``kr30_3.xml``, an MJCF with the
kinematics of pursuit's own URDF and assumed masses, inertias and servo gains; see the file's
comments and docs/physics.md) and the UR5 (``ur5.urdf``, its real inertials, compiled by MuJoCo;
position servos, damping and armature added here). Each joint is a MuJoCo ``position`` actuator
with velocity feedback (a PD servo), torque limits, gravity on.

The loop (:func:`pursue`): every controller period (4 ms) the controller steps on the joint
state MuJoCo measures, and its program position becomes the servos' setpoint, held until the
next tick while MuJoCo integrates at its own step (1 ms). Metrics as ``pursuit run``'s
summary: settle time (|e| stays below 1 cm), RMS |e| after settling, φ rise (the sum of the
rises of the angle between the target's and the tool's velocity, sampled every 10 ms).

Needs ``pip install mujoco``.
"""

from __future__ import annotations

import math
import pathlib
from typing import Callable, Dict, Optional, Sequence, Tuple

import numpy as np

import mujoco

from ._native import Controller, Robot

MODELS = pathlib.Path(__file__).resolve().parent / "models"

# UR5 servos (assumed): T ≈ 0.03 s, ζ ≈ 0.6 at a mid configuration, torque limits of the URDF.
_UR5_ARMATURE = [0.5, 0.5, 0.3, 0.05, 0.05, 0.05]
_UR5_DAMPING = [5.0, 5.0, 3.0, 0.5, 0.5, 0.5]
_UR5_FORCE = [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
UR5_Q_TUNE = [0.0, -1.2, 1.4, -1.77, -1.57, 0.0]


def _servo_gains(model: "mujoco.MjModel", q: Sequence[float], t: float, zeta: float):
    """kp = I/T², kv = 2ζI/T − damping with I = M_ii + armature at q (joints 0..n-1)."""
    d = mujoco.MjData(model)
    d.qpos[: len(q)] = q
    mujoco.mj_forward(model, d)
    m = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, m)
    inertia = np.diag(m).copy()
    kp = inertia / t**2
    kv = np.maximum(2.0 * zeta * inertia / t - model.dof_damping, 0.0)
    return kp, kv


def load_ur5(t: float = 0.03, zeta: float = 0.6) -> "mujoco.MjModel":
    """The UR5 from its URDF (real inertials) with PD position servos tuned for (T, ζ) at
    :data:`UR5_Q_TUNE`, joint damping and armature (assumed), gravity compensated through the
    actuators, a ``tool0`` site and a 1 ms step."""
    spec = mujoco.MjSpec.from_file(str(MODELS / "ur5.urdf"))
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    names = [j.name for j in spec.joints]
    for j, arm, damp in zip(spec.joints, _UR5_ARMATURE, _UR5_DAMPING):
        j.armature = arm
        if np.ndim(j.damping) == 0:  # MuJoCo 3: a number; 4: coefficients, linear first
            j.damping = damp
        else:
            j.damping = np.array([damp] + [0.0] * (len(j.damping) - 1))
        j.actgravcomp = True
    for b in spec.bodies:
        if b.name != "world":
            b.gravcomp = 1.0
    tool = spec.body("tool0")
    tool.add_site(name="tool0")
    probe = spec.compile()
    kp, kv = _servo_gains(probe, UR5_Q_TUNE, t, zeta)
    for i, n in enumerate(names):
        a = spec.add_actuator(name=n, target=n, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=float(kp[i]), kv=float(kv[i]))
        a.forcelimited = True
        a.forcerange = [-_UR5_FORCE[i], _UR5_FORCE[i]]
    return spec.compile()


def load_kr30_3() -> "mujoco.MjModel":
    """The KUKA KR 30-3 MJCF (``models/kr30_3.xml``)."""
    return mujoco.MjModel.from_xml_path(str(MODELS / "kr30_3.xml"))


class Plant:
    """A MuJoCo model whose first ``n`` joints pursuit controls (the others held at
    ``hold_q`` by their servos); ``site`` is the tool point (for checks)."""

    def __init__(self, model: "mujoco.MjModel", n: int, site: str,
                 hold_q: Optional[Sequence[float]] = None):
        self.model = model
        self.data = mujoco.MjData(model)
        self.n = n
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        self.hold_q = np.zeros(model.nu - n) if hold_q is None else np.asarray(hold_q, float)

    @classmethod
    def kr30_3(cls, transport: bool = True) -> "Plant":
        """The KR 30-3: the transport axes A1..A3 with the wrist held at 0 and the flange as
        the tool point (``kr30-3-transport``), or all six axes with tool0 (``kr30-3``)."""
        m = load_kr30_3()
        return cls(m, 3, "flange") if transport else cls(m, 6, "tool0")

    @classmethod
    def ur5(cls) -> "Plant":
        return cls(load_ur5(), 6, "tool0")

    @property
    def t(self) -> float:
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[: self.n].copy()

    @property
    def qd(self) -> np.ndarray:
        return self.data.qvel[: self.n].copy()

    def reset(self, q: Sequence[float]) -> None:
        """At rest at q (the held joints at ``hold_q``), setpoints there."""
        mujoco.mj_resetData(self.model, self.data)
        full = np.concatenate([np.asarray(q, float), self.hold_q])
        self.data.qpos[: len(full)] = full
        self.data.ctrl[:] = full
        mujoco.mj_forward(self.model, self.data)

    def hold(self, setpoint: Sequence[float], duration: float) -> None:
        """Hold the servos' setpoint for ``duration`` (MuJoCo steps at its own step)."""
        self.data.ctrl[: self.n] = setpoint
        self.data.ctrl[self.n:] = self.hold_q
        steps = max(1, int(round(duration / self.model.opt.timestep)))
        for _ in range(steps):
            mujoco.mj_step(self.model, self.data)

    def tool_position(self) -> np.ndarray:
        """The tool site's position (base frame) [m]."""
        return self.data.site_xpos[self.site].copy()

    def tool_velocity(self) -> np.ndarray:
        """The tool site's linear velocity (base frame) [m/s]."""
        v = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self.site, v, 0)
        return v[3:].copy()

    def servo_modes(self, q: Sequence[float], joints: Optional[int] = None):
        """The coupled servo modes at q: the poles of M(q)ẍ + Cẋ + Kx = Ku over the first
        ``joints`` joints (the others rigid; default: the controlled ones), K = kp, C = kv +
        damping. Returns [(T, ζ)] of each complex pair (T = 1/|s|, ζ = −Re s/|s|), slowest first
        — what one-joint-at-a-time identification cannot see: the inertia coupling of the joints
        splits their servos' modes."""
        k = self.n if joints is None else joints
        d = mujoco.MjData(self.model)
        full = np.concatenate([np.asarray(q, float), self.hold_q])
        d.qpos[: len(full)] = full
        mujoco.mj_forward(self.model, d)
        m = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, d, m)
        m = m[:k, :k]
        kp = np.diag(self.model.actuator_gainprm[:k, 0])
        c = np.diag(-self.model.actuator_biasprm[:k, 2] + self.model.dof_damping[:k])
        a = np.block([[np.zeros((k, k)), np.eye(k)],
                      [-np.linalg.solve(m, kp), -np.linalg.solve(m, c)]])
        s = np.linalg.eigvals(a)
        s = s[s.imag > 1e-9]
        s = s[np.argsort(np.abs(s))]
        return [(1.0 / abs(p), -p.real / abs(p)) for p in s]


def _angle(u: np.ndarray, v: np.ndarray) -> Optional[float]:
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu < 1e-6 or nv < 1e-6:
        return None
    c = float(np.clip(np.dot(u, v) / (nu * nv), -1.0, 1.0))
    return math.acos(c)


Target = Callable[[float], Dict[str, np.ndarray]]


def paper_target(t: float) -> Dict[str, np.ndarray]:
    """The paper's target law (9): (0.25 sin 0.5t + 1.25, −0.3t + 1.5, 0.3) m."""
    return {
        "position": np.array([0.25 * math.sin(0.5 * t) + 1.25, -0.3 * t + 1.5, 0.3]),
        "velocity": np.array([0.125 * math.cos(0.5 * t), -0.3, 0.0]),
        "acceleration": np.array([-0.0625 * math.sin(0.5 * t), 0.0, 0.0]),
    }


def pursue(plant: Plant, robot: Robot, controller: Controller, target: Target,
           q0: Sequence[float], duration: float, settle_threshold: float = 0.01,
           pose: bool = False) -> Dict[str, object]:
    """The closed loop: pursuit ticks every ``controller.period`` on MuJoCo's measured joint
    state; the program position is the servo setpoint. Returns the trace (``t``, ``e_norm``,
    ``q``, ``e_joint`` = J⁻¹e for a square position task, ``lambda`` and the setpoint ``cmd`` per
    tick) and the summary
    (``settle_time_s``, ``rms_error_after_settle_m``, ``phi_rise_deg``, ``final_error_m``,
    ``max_torque_fraction``)."""
    h = controller.period
    plant.reset(q0)
    controller.reset(np.asarray(q0, float))
    ticks = int(round(duration / h))
    ts, es, qs, ejs, lams, cmds = [], [], [], [], [], []
    last_above = None
    phi_prev, phi_rise, next_phi = None, 0.0, 0.0
    torque_frac = 0.0
    limits = np.abs(plant.model.actuator_forcerange[:, 1])
    for k in range(ticks + 1):
        t = k * h
        q, qd = plant.q, plant.qd
        tg = target(t)
        _, jac, _ = robot.kinematics(q, qd)
        # The metrics on MuJoCo's true tool point (it includes what the controller's model
        # leaves out, e.g. the held wrist's deflection), the controller on its own model.
        tool, v_tool = plant.tool_position(), plant.tool_velocity()
        e = tg["position"] - tool
        en = float(np.linalg.norm(e))
        if en >= settle_threshold:
            last_above = t
        if t + 1e-12 >= next_phi:
            phi = _angle(tg["velocity"], v_tool)
            if phi is not None:
                deg = math.degrees(phi)
                if phi_prev is not None:
                    phi_rise += max(deg - phi_prev, 0.0)
                phi_prev = deg
            next_phi += 0.01
        ts.append(t)
        es.append(en)
        qs.append(q)
        if jac.shape[1] == 3 and not pose:
            ejs.append(np.linalg.solve(jac[:3], e))
        if k == ticks:
            break
        kw = {k2: tg[k2] for k2 in ("velocity", "acceleration", "orientation",
                                    "angular_velocity", "angular_acceleration") if k2 in tg}
        out = controller.step(q, qd, tg["position"], **kw)
        lams.append(out["lambda"])
        cmds.append(out["q"])
        plant.hold(out["q"], h)
        torque_frac = max(torque_frac,
                          float(np.max(np.abs(plant.data.actuator_force) / limits)))
    ts_a, es_a = np.array(ts), np.array(es)
    # As pursuit run's summary: the last sample at or above the threshold (0 if none); none if
    # the run ends above it; the RMS over the samples after it.
    settle = None if es_a[-1] >= settle_threshold else (last_above or 0.0)
    after = es_a[ts_a > settle] if settle is not None else np.array([])
    if settle == 0.0 and last_above is None:
        after = es_a
    return {
        "trace": {"t": ts_a, "e_norm": es_a, "q": np.array(qs),
                  "e_joint": np.array(ejs) if ejs else None, "lambda": np.array(lams),
                  "cmd": np.array(cmds)},
        "summary": {
            "settle_time_s": settle,
            "rms_error_after_settle_m": float(np.sqrt(np.mean(after**2))) if after.size else None,
            "phi_rise_deg": phi_rise,
            "final_error_m": float(es_a[-1]),
            "max_torque_fraction": torque_frac,
        },
    }


def excite(plant: Plant, q0: Sequence[float], kind: str = "step", amplitude: float = 0.05,
           duration: float = 1.0, period: float = 0.004, seed: int = 1
           ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Excite every controlled joint through its servo from rest at q0, sampled every
    ``period`` (the setpoint held in between, as the controller does), one joint after the other
    in windows of ``duration``: ``"step"`` (±amplitude at 0.1 s into the window, back at its
    middle) or ``"chirp"`` (0.5 → 8 Hz, amplitude ``amplitude``, faded in and out). Returns
    (t, cmd, q), cmd and q (samples, joints)."""
    rng = np.random.default_rng(seed)
    plant.reset(q0)
    q0 = np.asarray(q0, float)
    n = plant.n
    # One joint at a time, each in its own window of `duration` (the others held): the coupled
    # dynamics then disturbs a joint only through the others' reactions.
    ticks = int(round(n * duration / period))
    t = np.arange(ticks + 1) * period
    cmd = np.tile(q0, (ticks + 1, 1))
    for j in range(n):
        w0 = j * duration
        tw = t - w0
        inside = (tw >= 0) & (tw < duration)
        if kind == "step":
            sign = 1.0 if j % 2 == 0 else -1.0
            cmd[inside & (tw >= 0.1) & (tw < duration / 2), j] += sign * amplitude
        elif kind == "chirp":
            ph = rng.uniform(0, 2 * math.pi)
            f0, f1 = 0.5, 8.0
            x = np.clip(tw, 0, duration)
            phase = 2 * math.pi * (f0 * x + (f1 - f0) * x**2 / (2 * duration))
            ramp = np.minimum(x / 0.2, 1) * np.minimum((duration - x) / 0.2, 1)
            cmd[inside, j] += (amplitude * np.sin(phase) * ramp)[inside]
        else:
            raise ValueError(f"kind: '{kind}': expected \"step\" or \"chirp\"")
    qs = np.zeros_like(cmd)
    for k in range(ticks + 1):
        qs[k] = plant.q
        if k < ticks:
            plant.hold(cmd[k], period)
    return t, cmd, qs


def write_response(path: "str | pathlib.Path", t: np.ndarray, cmd: np.ndarray,
                   q: np.ndarray) -> None:
    """The ``t,cmd1..cmdN,q1..qN`` CSV ``pursuit identify`` reads."""
    n = cmd.shape[1]
    head = ["t"] + [f"cmd{j + 1}" for j in range(n)] + [f"q{j + 1}" for j in range(n)]
    rows = np.column_stack([t, cmd, q])
    np.savetxt(path, rows, delimiter=",", header=",".join(head), comments="", fmt="%.9g")
