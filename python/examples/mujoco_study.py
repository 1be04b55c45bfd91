"""MuJoCo in the loop (docs/physics.md): identify the KR 30-3's servos from a response, tune λ
from the identified model, run the paper's case on MuJoCo next to pursuit's drive-model
simulation, find the λ at which MuJoCo's loop starts to oscillate, and a 6-D pose case on the
UR5 and the KR 30-3's six axes. Writes OUT/response_kr30.csv, OUT/report.md, OUT/summary.json and the plots (SVG):
paper_error.svg (|e| on MuJoCo vs the drive model), identified_a1..a3.svg (identified vs
measured servo response); default OUT = out/mujoco.

    pip install ./python mujoco
    python python/examples/mujoco_study.py [OUT] [--pursuit path/to/pursuit]
"""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys

import numpy as np

import pursuit
from pursuit import mujoco_plant as mp

ROOT = pathlib.Path(__file__).resolve().parents[2]
PAPER = (ROOT / "examples" / "scenarios" / "paper.toml").read_text()


def paper_scenario(lam: str, drive: dict, offset=(0.0, 0.0, 0.8), duration=6.0) -> str:
    """The paper's case, discrete 4 ms, position hold, no delay (the MuJoCo loop's timing)."""
    return f"""
[robot]
preset = "kr30-3-transport"
[target]
position = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]
[initial]
offset = [{offset[0]}, {offset[1]}, {offset[2]}]
[controller]
xi = 0.8
period = 0.004
delay = 0
hold = "position"
lambda = {lam}
[drive]
model = "servo2"
T = {drive["T"]}
zeta = {drive["zeta"]}
[limits]
enforce = false
[sim]
duration = {duration}
step = 0.0005
"""


def identify_cli(exe: str, csv: pathlib.Path) -> dict:
    p = subprocess.run([exe, "identify", str(csv), "--json"], capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"pursuit identify: {p.stderr.strip()}")
    return json.loads(p.stdout)


def q_start(text: str) -> np.ndarray:
    r = pursuit.run(text.replace("duration = 6.0", "duration = 0.004"))
    return np.array([r.trace[f"q{i}"][0] for i in (1, 2, 3)])


def mujoco_paper(text: str, duration: float, q0: np.ndarray) -> dict:
    plant = mp.Plant.kr30_3()
    robot = pursuit.Robot.load("kr30-3-transport")
    c = pursuit.Controller(scenario=text)
    return mp.pursue(plant, robot, c, mp.paper_target, q0, duration)


def oscillation_grows(res: dict, omega: float, h: float) -> bool:
    """docs/stability.md §7's test on MuJoCo's run: the joint-space error's oscillatory part (minus
    its centred moving average over one period 2π/ω) over the last window vs the window before,
    each a whole number of half periods, together the second half of the run."""
    ej = res["trace"]["e_joint"]
    t = res["trace"]["t"]
    if not np.all(np.isfinite(ej)) or np.max(np.abs(ej)) > 10:
        return True
    w = max(3, int(round(2 * math.pi / omega / h)) | 1)
    kern = np.ones(w) / w
    osc = np.stack([ej[:, j] - np.convolve(ej[:, j], kern, mode="same") for j in range(ej.shape[1])], 1)
    half = max(1, int(round(math.pi / omega / h)))
    n = len(t)
    m = (n // 2 // (2 * half)) * half  # each window a whole number of half periods
    last = osc[n - w // 2 - m: n - w // 2]
    prev = osc[n - w // 2 - 2 * m: n - w // 2 - m]
    r_last, r_prev = np.sqrt(np.mean(last**2)), np.sqrt(np.mean(prev**2))
    return not (r_last < 1e-5 or r_last < r_prev)


def pose_case(plant: "mp.Plant", robot: "pursuit.Robot", q0, duration: float = 4.0,
              speed: float = 0.08) -> dict:
    """6-D pose task: the tool pursues a frame moving on a line along the base y axis at
    ``speed`` and turning about the base z axis at 0.2 rad/s, starting 5 cm (along x) and
    0.1 rad off; λ = 8 fixed, 4 ms."""
    q0 = np.asarray(q0, float)
    pose0, _, _ = robot.kinematics(q0)
    p0, r0 = pose0[:3, 3].copy(), pose0[:3, :3].copy()
    w = 0.2

    def rz(a):
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    def target(t):
        return {
            "position": p0 + np.array([0.05, speed * t, 0.0]),
            "velocity": np.array([0.0, speed, 0.0]),
            "acceleration": np.zeros(3),
            "orientation": rz(0.1 + w * t) @ r0,
            "angular_velocity": np.array([0.0, 0.0, w]),
            "angular_acceleration": np.zeros(3),
        }

    c = pursuit.Controller(robot, lam=8.0, xi=0.8, task="pose", period=0.004, q0=q0)
    res = mp.pursue(plant, robot, c, target, q0, duration, pose=True)
    tg = target(duration)
    pose, _, _ = robot.kinematics(plant.q)
    rel = tg["orientation"] @ pose[:3, :3].T
    res["summary"]["orientation_final_error_rad"] = float(
        math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1) / 2))))
    return res


def ur5_pose_case(duration: float = 4.0) -> dict:
    """The pose case on the UR5 (from :data:`mp.UR5_Q_TUNE`)."""
    robot = pursuit.Robot.load(str(mp.MODELS / "ur5.urdf"), tip="tool0")
    return pose_case(mp.Plant.ur5(), robot, mp.UR5_Q_TUNE, duration)


def kr30_pose_case(duration: float = 4.0) -> dict:
    """The pose case on the KR 30-3's six axes (tool0), from (0, −80°, 100°, 0, 40°, 0), the
    frame moving at 0.2 m/s."""
    q0 = np.radians([0.0, -80.0, 100.0, 0.0, 40.0, 0.0])
    return pose_case(mp.Plant.kr30_3(transport=False), pursuit.Robot.load("kr30-3"), q0,
                     duration, speed=0.2)


def svg_plot(path: pathlib.Path, series, title: str, xlabel: str, ylabel: str,
             logy: bool = False) -> None:
    """A dependency-free line plot: ``series`` = [(label, x, y, colour)]."""
    w, h, l, r, t, b = 720, 400, 70, 20, 30, 50
    xs = np.concatenate([np.asarray(x, float) for _, x, _, _ in series])
    ys = [np.asarray(y, float) for _, _, y, _ in series]
    if logy:
        ys = [np.log10(np.maximum(y, 1e-9)) for y in ys]
    yall = np.concatenate(ys)
    x0, x1 = float(xs.min()), float(xs.max())
    y0, y1 = float(np.nanmin(yall)), float(np.nanmax(yall))
    if logy:
        y0, y1 = math.floor(y0), math.ceil(y1)
    pad = 0.05 * (y1 - y0 or 1.0)
    y0, y1 = (y0, y1) if logy else (y0 - pad, y1 + pad)

    def px(x):
        return l + (x - x0) / (x1 - x0) * (w - l - r)

    def py(y):
        return h - b - (y - y0) / (y1 - y0) * (h - t - b)

    o = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
         f'<rect width="{w}" height="{h}" fill="white"/>',
         f'<text x="{w / 2}" y="18" text-anchor="middle" font-size="14">{title}</text>',
         f'<rect x="{l}" y="{t}" width="{w - l - r}" height="{h - t - b}" fill="none" stroke="black"/>',
         f'<text x="{w / 2}" y="{h - 10}" text-anchor="middle">{xlabel}</text>',
         f'<text x="15" y="{h / 2}" text-anchor="middle" transform="rotate(-90 15 {h / 2})">{ylabel}</text>']
    for k in range(6):
        xv = x0 + k * (x1 - x0) / 5
        o.append(f'<text x="{px(xv):.1f}" y="{h - b + 16}" text-anchor="middle">{xv:.3g}</text>')
    ticks = range(int(y0), int(y1) + 1) if logy else [y0 + k * (y1 - y0) / 5 for k in range(6)]
    for yv in ticks:
        lab = f"1e{int(yv)}" if logy else f"{yv:.3g}"
        o.append(f'<text x="{l - 6}" y="{py(yv) + 4:.1f}" text-anchor="end">{lab}</text>')
        o.append(f'<line x1="{l}" x2="{w - r}" y1="{py(yv):.1f}" y2="{py(yv):.1f}" stroke="#ddd"/>')
    for i, ((label, x, _, colour), y) in enumerate(zip(series, ys)):
        pts = " ".join(f"{px(a):.1f},{py(c):.1f}" for a, c in zip(np.asarray(x, float), y)
                       if np.isfinite(c))
        o.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="1.5"/>')
        o.append(f'<text x="{w - r - 8}" y="{t + 18 + 16 * i}" text-anchor="end" fill="{colour}">{label}</text>')
    o.append("</svg>")
    path.write_text("\n".join(o) + "\n")


def model_response(t: np.ndarray, cmd: np.ndarray, t_c: float, zeta: float, delay: float,
                   q0: float) -> np.ndarray:
    """W(p) = e^{-τp}/(T²p² + 2ζTp + 1) on the held command, from rest at q0 (0.1 ms steps)."""
    y, v, out = q0, 0.0, []
    h = 1e-4
    for k in range(len(t)):
        out.append(y)
        if k + 1 == len(t):
            break
        n = max(1, int(round((t[k + 1] - t[k]) / h)))
        for i in range(n):
            s = t[k] + i * (t[k + 1] - t[k]) / n - delay
            u = cmd[max(0, min(len(t) - 1, int(np.searchsorted(t, s, side="right")) - 1))]
            v += (t[k + 1] - t[k]) / n * ((u - y) / t_c**2 - 2 * zeta * v / t_c)
            y += (t[k + 1] - t[k]) / n * v
    return np.array(out)


def _num(v, fmt: str = ".2f") -> str:
    return "n/a" if v is None else format(v, fmt)


def main() -> None:
    args = sys.argv[1:]
    exe = str(ROOT / "target" / "release" / "pursuit")
    if "--pursuit" in args:
        i = args.index("--pursuit")
        exe = args[i + 1]
        del args[i: i + 2]
    out = pathlib.Path(args[0] if args else ROOT / "out" / "mujoco")
    out.mkdir(parents=True, exist_ok=True)
    report = {}

    # 1. Excite the KR 30-3's transport axes (one at a time, ±0.01 rad steps through the servo at
    # the paper's start), identify, tune.
    q0 = q_start(paper_scenario("{ mode = \"fixed\", value = 8.0 }", {"T": 0.03, "zeta": 0.6}))
    plant = mp.Plant.kr30_3()
    t, cmd, q = mp.excite(plant, q0, "step", 0.01, 1.0)
    csv = out / "response_kr30.csv"
    mp.write_response(csv, t, cmd, q)
    ident = identify_cli(exe, csv)
    # Identified vs measured: each joint's step window.
    for j, jf in enumerate(ident["joints"]):
        win = (t >= j * 1.0) & (t < (j + 1) * 1.0)
        tw = t[win]
        model = model_response(tw, cmd[win, j], jf["T"], jf["zeta"], jf["delay_s"], q[win, j][0])
        svg_plot(out / f"identified_a{j + 1}.svg",
                 [("MuJoCo (measured)", tw, 1e3 * (q[win, j] - q0[j]), "#c0392b"),
                  (f"identified T={jf['T']:.4f} s, zeta={jf['zeta']:.3f}", tw,
                   1e3 * (model - q0[j]), "#2471a3"),
                  ("setpoint", tw, 1e3 * (cmd[win, j] - q0[j]), "#7f8c8d")],
                 f"A{j + 1}: servo step response", "t [s]", "q - q0 [mrad]")
    t2, c2, q2 = mp.excite(plant, q0, "chirp", 0.005, 2.0)
    chirp = pursuit.identify(t2, c2, q2)
    report["identified_step"] = ident["joints"]
    ur5 = mp.Plant.ur5()
    tu, cu, qu = mp.excite(ur5, mp.UR5_Q_TUNE, "step", 0.01, 1.0)
    report["identified_ur5_step"] = pursuit.identify(tu, cu, qu)["joints"]
    report["identified_chirp"] = chirp["joints"]
    drive = ident["drive"]
    tune = pursuit.tune(drive["T"], drive["zeta"], xi=0.8, period=0.004, delay=0,
                        hold="position", settle_time=1.5)
    crit = pursuit.tune(drive["T"], drive["zeta"], xi=0.8, period=0.004, delay=0,
                        hold="position", min_damping=1e-4)
    omega = max(abs(p["im"]) for p in crit["poles_at_max"] if p["damping"] < 0.05)
    lam_crit = tune["lambda_crit"]
    lmin, lmax = tune["lambda_min_recommended"], tune["lambda_max_recommended"]
    report["drive"] = drive
    report["tune"] = {"lambda_crit": lam_crit, "lambda_min": lmin, "lambda_max": lmax,
                      "omega_crit": omega}

    # 2. The paper's case with the recommended bounds: MuJoCo vs the drive-model simulation.
    lam = (f"{{ mode = \"adaptive\", min = {lmin:.4f}, max = {lmax:.4f}, rate = 80.0, "
           f"initial = {lmax:.4f} }}")
    text = paper_scenario(lam, drive)
    sim_run = pursuit.run(text.replace("step = 0.0005", "step = 0.0005\ntrace_every = 0.004"))
    sim = sim_run.summary
    muj = mujoco_paper(text, 6.0, q_start(text))
    svg_plot(out / "paper_error.svg",
             [("MuJoCo KR 30-3", muj["trace"]["t"], muj["trace"]["e_norm"], "#c0392b"),
              ("drive model (pursuit run)", sim_run.trace["t"], sim_run.trace["e_norm"], "#2471a3")],
             "The paper's case, recommended λ bounds: tracking error", "t [s]", "|e| [m]",
             logy=True)
    keys = ["settle_time_s", "rms_error_after_settle_m", "phi_rise_deg", "final_error_m"]
    report["paper_case"] = {"mujoco": muj["summary"], "drive_model": {k: sim[k] for k in keys}}

    # 3. The λ at which MuJoCo's loop starts to oscillate (fixed λ, 5 cm offset, 3 s; bisection
    # on [0.6, 1.4]·λcrit).
    def grows(lam_v: float) -> bool:
        txt = paper_scenario(f"{{ mode = \"fixed\", value = {lam_v:.5f} }}", drive,
                             offset=(0.0, 0.0, 0.05), duration=3.0)
        res = mujoco_paper(txt, 3.0, q_start(txt))
        return oscillation_grows(res, omega, 0.004)

    lo, hi = 0.6 * lam_crit, 1.4 * lam_crit
    sweep = [(lo, grows(lo)), (hi, grows(hi))]
    if not sweep[0][1] and sweep[1][1]:
        for _ in range(8):
            mid = 0.5 * (lo + hi)
            g = grows(mid)
            sweep.append((mid, g))
            lo, hi = (lo, mid) if g else (mid, hi)
        observed = 0.5 * (lo + hi)
    else:
        observed = None
    # The same identification from a tracking record: the paper's case at λ = 8 on MuJoCo,
    # setpoints vs measured joints (all three axes moving together, coupled through the inertia).
    txt = paper_scenario("{ mode = \"fixed\", value = 8.0 }", drive, offset=(0.0, 0.0, 0.05),
                         duration=3.0)
    rec = mujoco_paper(txt, 3.0, q_start(txt))["trace"]
    track = pursuit.identify(rec["t"][:-1], rec["cmd"], rec["q"][:-1])
    tt = [j["T"] for j in track["joints"]]
    tz = [j["zeta"] for j in track["joints"]]
    crit_track = pursuit.tune(tt, tz, xi=0.8, period=0.004, delay=0, hold="position",
                              min_damping=0.1)["lambda_crit"]
    report["identified_tracking"] = track["joints"]
    # The model's own answer: the slowest coupled servo mode at the start (A1..A3, wrist rigid).
    modes = plant.servo_modes(q0)
    mt, mz = modes[0]
    crit_modal = pursuit.tune(mt, mz, xi=0.8, period=0.004, delay=0, hold="position",
                              min_damping=0.1)["lambda_crit"]
    report["coupled_modes"] = [{"T": a, "zeta": b} for a, b in modes]
    report["lambda_oscillation"] = {
        "predicted": lam_crit, "observed_mujoco": observed,
        "error_pct": None if observed is None else 100 * (observed / lam_crit - 1),
        "predicted_from_tracking_record": crit_track,
        "error_pct_tracking": None if observed is None else 100 * (observed / crit_track - 1),
        "predicted_from_coupled_mode": crit_modal,
        "error_pct_coupled_mode": None if observed is None else 100 * (observed / crit_modal - 1),
        "runs": [{"lambda": l, "grows": g} for l, g in sweep],
    }

    # 4. A 6-D pose case on the UR5 and on the KR 30-3's six axes.
    report["ur5_pose_case"] = ur5_pose_case()["summary"]
    report["kr30_pose_case"] = kr30_pose_case()["summary"]

    (out / "summary.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = ["# MuJoCo in the loop", "", "## Identified servos (KR 30-3, A1..A3, steps)", "",
             "| joint | T [s] | ζ | delay [s] | fit RMS [rad] | chirp T | chirp ζ |", "|---|---|---|---|---|---|---|"]
    for a, b in zip(ident["joints"], chirp["joints"]):
        lines.append(f"| {a['name']} | {a['T']:.4f} | {a['zeta']:.3f} | {a['delay_s']:.3f} | "
                     f"{a['fit_rms']:.2e} | {b['T']:.4f} | {b['zeta']:.3f} |")
    lines.append("")
    lines.append("UR5, the same steps: " + ", ".join(
        f"{j['name']} T {j['T']:.4f} ζ {j['zeta']:.3f}" for j in report["identified_ur5_step"]))
    lines += ["", f"Slowest: T = {drive['T']:.4f} s, ζ = {drive['zeta']:.3f}; tune (4 ms, position "
              f"hold, delay 0): λcrit = {lam_crit:.2f}, recommended [{lmin:.2f}, {lmax:.2f}]", "",
              "## Paper's case, recommended bounds", "", "| | settle [s] | RMS after [mm] | φ rise [deg] |",
              "|---|---|---|---|"]
    for name, s in (("MuJoCo", muj["summary"]), ("drive model (pursuit run)", sim)):
        st = s["settle_time_s"]
        rms = s["rms_error_after_settle_m"]
        lines.append(f"| {name} | {st if st is None else round(st, 3)} | "
                     f"{rms if rms is None else round(1e3 * rms, 3)} | {s['phi_rise_deg']:.1f} |")
    lo_ = report["lambda_oscillation"]
    lines += ["", f"## λ at which the loop starts to oscillate", "",
              f"predicted λcrit {lam_crit:.2f} (step identification); MuJoCo {_num(lo_['observed_mujoco'])} "
              f"({_num(lo_['error_pct'], '+.1f')} %)",
              f"predicted from the tracking record's identification "
              f"{lo_['predicted_from_tracking_record']:.2f} ({_num(lo_['error_pct_tracking'], '+.1f')} %): "
              + ", ".join(f"{j['name']} T {j['T']:.4f} ζ {j['zeta']:.3f}" for j in track["joints"]),
              f"predicted from the slowest coupled servo mode (T {mt:.4f}, ζ {mz:.3f}) "
              f"{crit_modal:.2f} ({_num(lo_['error_pct_coupled_mode'], '+.1f')} %)",
              "", "## 6-D pose cases", "",
              "| robot | settle [s] | RMS after [mm] | φ rise [deg] | final [mm] | final angle [rad] | peak torque / limit |",
              "|---|---|---|---|---|---|---|"]
    for name, key in (("UR5", "ur5_pose_case"), ("KR 30-3 (six axes)", "kr30_pose_case")):
        c = report[key]
        lines.append("| {} | {} | {} | {:.1f} | {:.3f} | {:.2e} | {:.2f} |".format(
            name, _num(c["settle_time_s"], ".3f"),
            _num(None if c["rms_error_after_settle_m"] is None
                 else 1e3 * c["rms_error_after_settle_m"], ".3f"),
            c["phi_rise_deg"], 1e3 * c["final_error_m"], c["orientation_final_error_rad"],
            c["max_torque_fraction"]))
    (out / "report.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
