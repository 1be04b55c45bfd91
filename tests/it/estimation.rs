//! The measured-target mode (issue 6): the estimator-fed controller against the known-law run,
//! the pursuit law against the baseline servo on the same measurements, dropouts and target
//! loss, the allocation-free tracker tick and scenario errors (`pursuit live`: `live_mode.rs`).

use pursuit_sim::scenario::{LoadOptions, Scenario};
use pursuit_sim::sim::{run, Sample, Summary, TraceSink};

use crate::cli::assert_bad_input;
use crate::common::data;

/// Every trace row: t, |e|, program q̈, actual q̇.
#[derive(Default)]
pub(crate) struct Rec {
    pub(crate) t: Vec<f64>,
    pub(crate) e: Vec<f64>,
    pub(crate) qdd: Vec<[f64; 3]>,
    pub(crate) qd: Vec<[f64; 3]>,
}

impl TraceSink for Rec {
    fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        self.t.push(s.t);
        self.e.push(s.e_norm);
        self.qdd.push([s.qdd[0], s.qdd[1], s.qdd[2]]);
        self.qd.push([s.qd[0], s.qd[1], s.qd[2]]);
        Ok(())
    }
}

/// The paper's robot and law, a 4 ms controller with servo drives; `extra` adds or overrides
/// sections (`[measurement]`, `[estimator]`, controller keys via `controller_extra`).
pub(crate) fn paper_measured(controller_extra: &str, extra: &str, duration: f64) -> String {
    format!(
        r#"
[robot]
preset = "kr30-3-transport"
[target]
position = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]
{extra}
[initial]
offset = [0.0, 0.0, 0.8]
[controller]
xi = 0.8
period = 0.004
delay = 0
hold = "acceleration"
lambda = {{ mode = "fixed", value = 12.0 }}
{controller_extra}
[drive]
model = "servo2"
T = 0.018
zeta = 0.55
[sim]
duration = {duration}
step = 0.0004
trace_every = 0.004
rms_from = 2.0
"#
    )
}

pub(crate) fn load(text: &str) -> Scenario {
    Scenario::from_str(
        text,
        "test.toml",
        "test",
        &LoadOptions { base_dir: data("") },
    )
    .unwrap_or_else(|e| panic!("{e}"))
}

pub(crate) fn simulate(text: &str) -> (Summary, Rec) {
    let sc = load(text);
    let mut rec = Rec::default();
    let s = run(&sc, &mut rec).unwrap();
    assert!(!s.diverged, "{:?}", s.diverged_reason);
    (s, rec)
}

pub(crate) const CAMERA: &str = r#"
[measurement]
rate = 30.0
latency = 0.05
noise_pos = 0.001
seed = 1
"#;

#[test]
fn zero_noise_zero_latency_converges_to_the_known_law_run() {
    let (known, rk) = simulate(&paper_measured("", "", 6.0));
    let meas = "[measurement]\nrate = 30.0\nlatency = 0.0\nnoise_pos = 0.0\nseed = 1\n";
    let (est, re) = simulate(&paper_measured("", meas, 6.0));
    let rms_k = known.rms_error_after_settle_m.unwrap();
    let rms_e = est.rms_error_after_settle_m.unwrap();
    let worst_after =
        rk.t.iter()
            .zip(rk.e.iter().zip(&re.e))
            .filter(|(t, _)| **t >= 2.0)
            .map(|(_, (a, b))| (a - b).abs())
            .fold(0.0, f64::max);
    eprintln!(
        "known-law rms {rms_k:.3e} m, estimator-fed {rms_e:.3e} m; max |Δ|e|| after 2 s {worst_after:.3e} m; final {:.3e} vs {:.3e}",
        known.final_error_m, est.final_error_m
    );
    assert!(est.rejected_measurements == 0 && !est.target_lost);
    // Tolerance: 20 µm on |e| after 2 s, on the RMS and on the final error. What remains is the
    // lag of the constant-acceleration model's acceleration estimate behind the law's jerk
    // (≈ 1e-3 m/s², i.e. ≈ 1e-3/λ² ≈ 7 µm of tool error), not noise or latency.
    assert!(worst_after < 2e-5, "{worst_after:e}");
    assert!((rms_k - rms_e).abs() < 2e-5, "{rms_k:e} vs {rms_e:e}");
    assert!((known.final_error_m - est.final_error_m).abs() < 2e-5);
}

#[test]
fn pursuit_beats_the_baseline_on_the_same_camera_measurements() {
    let (p, _) = simulate(&paper_measured("law = \"pursuit\"", CAMERA, 8.0));
    let (b, _) = simulate(&paper_measured("law = \"servo-baseline\"", CAMERA, 8.0));
    let (rp, rb) = (
        p.rms_error_after_settle_m.unwrap(),
        b.rms_error_after_settle_m.unwrap(),
    );
    eprintln!(
        "30 Hz, 50 ms, 1 mm: pursuit rms {:.2} mm, baseline rms {:.2} mm (x{:.1})",
        rp * 1e3,
        rb * 1e3,
        rb / rp
    );
    assert!(rp <= 0.002, "pursuit rms {rp}");
    assert!(rb >= 5.0 * rp, "baseline rms {rb} vs pursuit {rp}");
    assert_eq!(p.measurements_used, b.measurements_used);
}

/// Largest tick-to-tick change of the program acceleration in `[t0, t1]` `[rad/s²]`.
fn max_qdd_step(r: &Rec, t0: f64, t1: f64) -> f64 {
    let mut worst: f64 = 0.0;
    for k in 1..r.t.len() {
        if r.t[k] >= t0 && r.t[k] <= t1 {
            for j in 0..3 {
                worst = worst.max((r.qdd[k][j] - r.qdd[k - 1][j]).abs());
            }
        }
    }
    worst
}

#[test]
fn dropout_is_bridged_and_reacquired_without_an_acceleration_jump() {
    let drop = format!("{CAMERA}dropouts = [{{ start = 3.0, duration = 0.5 }}]\n");
    let (s, r) = simulate(&paper_measured("", &drop, 6.0));
    let (_, r0) = simulate(&paper_measured(
        "",
        &format!("{drop}[estimator]\nreacquire_blend = 0.0\n"),
        6.0,
    ));
    assert!(!s.target_lost && !s.ended_at_rest);
    let e_gap =
        r.t.iter()
            .zip(&r.e)
            .filter(|(t, _)| **t >= 3.0 && **t <= 4.5)
            .map(|(_, e)| *e)
            .fold(0.0, f64::max);
    // Normal tracking: the steps between ticks caused by 30 Hz updates.
    let normal = max_qdd_step(&r, 2.0, 2.9);
    let reacq = max_qdd_step(&r, 3.5, 3.8);
    let unblended = max_qdd_step(&r0, 3.5, 3.8);
    eprintln!(
        "dropout: max |e| {:.2} mm over [3, 4.5] s; max |Δq̈| per tick: tracking {normal:.3}, re-acquisition {reacq:.3} (unblended {unblended:.3}) rad/s²",
        e_gap * 1e3
    );
    assert!(e_gap < 0.01, "max error over the dropout {e_gap}");
    // The limit: stop_decel = 2 rad/s² (the preset has no acceleration limits).
    assert!(reacq <= 2.0, "{reacq}");
    // No worse than a regular camera update, and smaller than without the blend.
    assert!(reacq <= normal, "{reacq} vs {normal}");
    assert!(reacq < unblended, "{reacq} vs unblended {unblended}");
}

#[test]
fn permanent_loss_ends_at_rest_within_limits() {
    let lost = format!("{CAMERA}dropouts = [{{ start = 3.0, duration = 100.0 }}]\n");
    let (s, r) = simulate(&paper_measured("stop_decel = 2.0", &lost, 6.0));
    let t_lost = s.target_lost_at_s.unwrap();
    eprintln!(
        "lost at {t_lost:.3} s, final speed rest: {}",
        s.ended_at_rest
    );
    assert!(s.target_lost && s.ended_at_rest);
    // 3.0 s last sample + timeout 0.2 + hold 0.8
    assert!((t_lost - 4.0).abs() < 0.04, "{t_lost}");
    let model = pursuit_core::Model::preset("kr30-3-transport").unwrap();
    let mut peak_acc: f64 = 0.0;
    for k in 0..r.t.len() {
        if r.t[k] >= t_lost + 0.004 {
            for j in 0..3 {
                peak_acc = peak_acc.max(r.qdd[k][j].abs());
                let vmax = model.joints()[j].max_velocity.unwrap();
                assert!(r.qd[k][j].abs() <= vmax, "joint {j} speed {}", r.qd[k][j]);
            }
        }
    }
    assert!(peak_acc <= 2.0 + 1e-9, "stop acceleration {peak_acc}");
}

/// servo-ff on the same camera estimate as the pursuit law: it tracks, the program and the
/// actual joints stay inside the model's limits, and the summary carries the effort beside the
/// error (figures printed for the docs).
#[test]
fn servo_ff_on_the_camera_estimate_tracks_within_the_limits() {
    let (p, _) = simulate(&paper_measured("", CAMERA, 8.0));
    let (f, rec) = simulate(&paper_measured("law = \"servo-ff\"", CAMERA, 8.0));
    let (f24, _) = simulate(&paper_measured(
        "law = \"servo-ff\"\nservo_gain = 24.0",
        CAMERA,
        8.0,
    ));
    for (name, s) in [
        ("pursuit", &p),
        ("servo-ff default K = 8", &f),
        ("servo-ff K=24", &f24),
    ] {
        eprintln!(
            "{name}: rms {:.3} mm from 2 s; program accel rms {:.3} / peak {:.3} rad/s², actual accel rms {:.3} / peak {:.3} rad/s², program jerk rms {:.1} rad/s³, time at limit {:.3} s",
            s.rms_error_after_settle_m.unwrap() * 1e3,
            s.program_accel_rms_max_rad_s2.unwrap(),
            s.program_accel_peak_max_rad_s2.unwrap(),
            s.actual_accel_rms_max_rad_s2.unwrap(),
            s.actual_accel_peak_max_rad_s2.unwrap(),
            s.program_jerk_rms_max_rad_s3.unwrap(),
            s.time_at_limit_s,
        );
        assert_eq!(
            (s.limit_violations, s.actual_limit_violations),
            (0, 0),
            "{name}"
        );
        assert!(!s.target_lost, "{name}");
    }
    // Tracking: the camera's 1 mm noise and 50 ms latency leave a few mm at most.
    let rms = f.rms_error_after_settle_m.unwrap();
    assert!(rms < 0.01, "servo-ff rms {rms}");
    assert!(rec.e.last().unwrap() < &0.01);
    // Effort beside the error: per joint, and the worst joint is the largest entry.
    let per_joint = f.program_accel_rms_rad_s2.as_ref().unwrap();
    assert_eq!(per_joint.len(), 3);
    let worst = per_joint.iter().map(|v| v.unwrap()).fold(0.0, f64::max);
    assert_eq!(Some(worst), f.program_accel_rms_max_rad_s2);
    assert!(f.program_accel_peak_max_rad_s2 >= f.program_accel_rms_max_rad_s2);
    assert!((f.time_at_limit_s - f.saturated_ticks as f64 * 0.004).abs() < 1e-12);
}

/// servo-ff on a 6-D pose task (the KR 30-3 conveyor example: one tick of delay, position hold,
/// the preset's speed limits and the example's acceleration limits) converges in position and
/// orientation, inside the limits.
#[test]
fn servo_ff_pose_task_converges_within_the_limits() {
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/scenarios/kr30_conveyor_pose.toml"),
    )
    .unwrap()
    .replace(
        "hold = \"position\"",
        "hold = \"position\"\nlaw = \"servo-ff\"",
    );
    let (s, _) = simulate(&text);
    eprintln!(
        "servo-ff pose: final {:.3} mm, {:.3} mrad; time at limit {:.3} s",
        s.final_error_m * 1e3,
        s.orientation_final_error_rad.unwrap() * 1e3,
        s.time_at_limit_s
    );
    assert_eq!((s.limit_violations, s.actual_limit_violations), (0, 0));
    assert!(s.settle_time_s.is_some());
    // The lag of one tick of delay at 0.25 m/s (1 mm) and 0.15 rad/s (0.6 mrad), plus margin.
    assert!(s.final_error_m < 2e-3, "{}", s.final_error_m);
    assert!(s.orientation_final_error_rad.unwrap() < 1.5e-3);
}

/// `feedback = "program"`: the pursuit law closed on its own program (the estimate ahead by
/// the drives' 2ζT) stays stable at a λ beyond the drives' λcrit, where the measured-feedback
/// law oscillates; the default (measured) keeps the paper's law, and the limits hold.
#[test]
fn program_feedback_is_stable_beyond_the_drives_lambda_crit() {
    let fast = "lambda = { mode = \"fixed\", value = 40.0 }";
    let lam12 = "lambda = { mode = \"fixed\", value = 12.0 }";
    let with =
        |extra: &str, lambda: &str| paper_measured(extra, CAMERA, 8.0).replace(lam12, lambda);
    let sc = load(&with("", fast));
    let mut rec = Rec::default();
    let measured = run(&sc, &mut rec).unwrap();
    let (program, _) = simulate(&with("feedback = \"program\"", fast));
    let (program12, _) = simulate(&with("feedback = \"program\"", lam12));
    let (default12, _) = simulate(&with("feedback = \"measured\"", lam12));
    let (plain12, _) = simulate(&paper_measured("", CAMERA, 8.0));
    let rms = |s: &Summary| s.rms_error_after_settle_m.unwrap_or(f64::INFINITY);
    eprintln!(
        "λ = 40: measured feedback {:.2} mm (diverged {}), program feedback {:.2} mm; λ = 12: program {:.2} mm, measured {:.2} mm",
        rms(&measured) * 1e3,
        measured.diverged,
        rms(&program) * 1e3,
        rms(&program12) * 1e3,
        rms(&default12) * 1e3
    );
    assert!(
        measured.diverged || rms(&measured) > 0.01,
        "{}",
        rms(&measured)
    );
    assert!(rms(&program) < 3e-3, "{}", rms(&program));
    assert!(rms(&program12) < 5e-3, "{}", rms(&program12));
    assert_eq!(
        (program.limit_violations, program.actual_limit_violations),
        (0, 0)
    );
    // "measured" is the default: the same run, bit for bit.
    assert_eq!(rms(&default12).to_bits(), rms(&plain12).to_bits());
}

/// `[drive] compensate`: the command through the inverse servo model makes the actual joints
/// follow the program (the drives' lag and overshoot are gone: the actual joint acceleration
/// equals the program's), so the known-law pursuit tracks closer than with the drives'
/// lag; a mis-identified model (T +25 %, ζ −20 %) keeps most of the gain; limits hold.
#[test]
fn drive_compensation_makes_the_drives_follow_the_program() {
    let with = |dc: &str| {
        paper_measured("", "", 6.0).replace("zeta = 0.55\n", &format!("zeta = 0.55\n{dc}"))
    };
    let (plain, _) = simulate(&with(""));
    let (exact, _) = simulate(&with("compensate = true\n"));
    let (off, _) = simulate(&with("compensate = { T = 0.0225, zeta = 0.44 }\n"));
    let (same, _) = simulate(&with("compensate = false\n"));
    let rms = |s: &Summary| s.rms_error_after_settle_m.unwrap();
    let accel = |s: &Summary| {
        (
            s.program_accel_rms_max_rad_s2.unwrap(),
            s.actual_accel_rms_max_rad_s2.unwrap(),
        )
    };
    eprintln!(
        "tool RMS: no compensation {:.3} µm, exact model {:.3} µm, T +25 % / zeta -20 % {:.3} µm; \
         program / actual accel RMS: {:?} and {:?}",
        rms(&plain) * 1e6,
        rms(&exact) * 1e6,
        rms(&off) * 1e6,
        accel(&plain),
        accel(&exact)
    );
    assert!(
        rms(&exact) < 0.25 * rms(&plain),
        "{} vs {}",
        rms(&exact),
        rms(&plain)
    );
    assert!(
        rms(&off) < 0.6 * rms(&plain),
        "{} vs {}",
        rms(&off),
        rms(&plain)
    );
    let (p, a) = accel(&exact);
    assert!((p - a).abs() <= 1e-3 * p, "program {p} vs actual {a}");
    for s in [&plain, &exact, &off] {
        assert_eq!((s.limit_violations, s.actual_limit_violations), (0, 0));
    }
    // `false` is the default, bit for bit.
    assert_eq!(rms(&same).to_bits(), rms(&plain).to_bits());
}

/// On the camera, with the law closed on its program: compensated drives need no lead and
/// track closer than the lead-compensated drives.
#[test]
fn drive_compensation_with_program_feedback_on_the_camera() {
    let lam = "lambda = { mode = \"fixed\", value = 12.0 }";
    let text = |dc: &str| {
        paper_measured("feedback = \"program\"", CAMERA, 8.0)
            .replace(lam, "lambda = { mode = \"fixed\", value = 40.0 }\nxi = 2.0")
            .replace("xi = 0.8\n", "")
            .replace("zeta = 0.55\n", &format!("zeta = 0.55\n{dc}"))
    };
    let (lead, _) = simulate(&text(""));
    let (dc, _) = simulate(&text("compensate = true\n"));
    let rms = |s: &Summary| s.rms_error_after_settle_m.unwrap();
    eprintln!(
        "program feedback, λ = 40, ξ = 2: lead 2ζT {:.3} mm, drive compensation {:.3} mm",
        rms(&lead) * 1e3,
        rms(&dc) * 1e3
    );
    assert!(rms(&dc) < rms(&lead), "{} vs {}", rms(&dc), rms(&lead));
    assert_eq!((dc.limit_violations, dc.actual_limit_violations), (0, 0));
}

/// `[controller] feed_forward`: "weighted" is the default (bit for bit), "full" feeds the
/// estimate's acceleration as it is; both track the camera target.
#[test]
fn feed_forward_weighted_is_the_default_and_full_differs() {
    let (default, _) = simulate(&paper_measured("", CAMERA, 6.0));
    let (weighted, _) = simulate(&paper_measured("feed_forward = \"weighted\"", CAMERA, 6.0));
    let (full, _) = simulate(&paper_measured("feed_forward = \"full\"", CAMERA, 6.0));
    let rms = |s: &Summary| s.rms_error_after_settle_m.unwrap();
    eprintln!(
        "feed-forward weighted {:.3} mm, full {:.3} mm",
        rms(&weighted) * 1e3,
        rms(&full) * 1e3
    );
    assert_eq!(rms(&default).to_bits(), rms(&weighted).to_bits());
    assert_ne!(rms(&full).to_bits(), rms(&weighted).to_bits());
    assert!(rms(&weighted) < 3e-3 && rms(&full) < 3e-3);
}

#[test]
fn measured_tick_allocates_nothing() {
    use pursuit_core::control::controller::PursuitController;
    use pursuit_sim::measured::MeasuredRun;
    use pursuit_sim::scenario::TargetSource;
    for law in [
        "law = \"pursuit\"",
        "law = \"servo-baseline\"",
        "law = \"servo-ff\"",
        "feedback = \"program\"",
    ] {
        let drop = format!("{CAMERA}dropouts = [{{ start = 1.0, duration = 2.0 }}]\n");
        let sc = load(&paper_measured(law, &drop, 4.0));
        let TargetSource::Law(target) = &sc.target;
        let truth = |t: f64| target.sample(t);
        let ctrl = PursuitController::new(&sc.model, sc.controller);
        let mut cs = ctrl.init(&sc.q0, &sc.qd0);
        let mut run = MeasuredRun::new(sc.measured.as_ref().unwrap(), ctrl, &cs).unwrap();
        let (mut q, mut qd) = ([0.0; 3], [0.0; 3]);
        q.copy_from_slice(&sc.q0);
        let count = crate::alloc_count::allocations_in(|| {
            for k in 0..1000 {
                let out = run.tick(&mut cs, k as f64 * 0.004, &q, &qd, 0.004, &truth);
                q.copy_from_slice(&out.q_program[..3]);
                qd.copy_from_slice(&out.qd_program[..3]);
            }
        });
        // Tracking, extrapolating, lost and stopping all ran.
        assert!(run.report().target_lost_at.is_some() && run.report().stopped);
        assert_eq!(count, 0, "{law}: {count} allocations in 1000 ticks");
    }
}

#[test]
fn measured_scenario_errors_name_file_line_and_key() {
    let dir = std::env::temp_dir().join(format!("pursuit-badmeas-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base = "[robot]\npreset = \"kr30-3-transport\"\n[target]\nposition = [\"1.2\", \"0.3*t\", \"0.5\"]\n";
    let cases = [
        ("cont.toml", "[measurement]\nrate = 30.0\n", "cont.toml:5: [measurement]: needs a discrete controller"),
        ("rate.toml", "[measurement]\nrate = -30.0\n[controller]\nperiod = 0.004\n", "rate.toml:6: [measurement] rate:"),
        ("drop.toml", "[measurement]\nrate = 30.0\ndropouts = [{ start = 1.0, duration = -0.5 }]\n[controller]\nperiod = 0.004\n", "drop.toml:7: [measurement] dropouts:"),
        ("kind.toml", "[measurement]\n[estimator]\nkind = \"kalman\"\nbandwidth = 3.0\n[controller]\nperiod = 0.004\n", "kind.toml:8: [estimator] bandwidth: key bandwidth does not apply"),
        ("law.toml", "[controller]\nperiod = 0.004\nlaw = \"servo\"\n", "law.toml:7: [controller] law: unknown variant `servo`"),
        ("claw.toml", "[controller]\nlaw = \"servo-baseline\"\n", "claw.toml:6: [controller] law: needs a discrete controller"),
        ("decel.toml", "[controller]\nperiod = 0.004\nstop_decel = -1.0\nlaw = \"servo-baseline\"\n", "decel.toml:7: [controller] stop_decel: must be positive"),
        ("unk.toml", "[measurement]\nnoise = 1.0\n[controller]\nperiod = 0.004\n", "unk.toml:6: [measurement] noise: unknown field"),
        ("blend.toml", "[measurement]\n[estimator]\nreacquire_blend = -1\n[controller]\nperiod = 0.004\n", "blend.toml:7: [estimator] reacquire_blend:"),
        ("conv.toml", "[conveyor]\nspeed = 0.2\nencoder_rate = -1.0\n[controller]\nperiod = 0.004\n", "conv.toml:7: [conveyor] encoder_rate:"),
        ("cdir.toml", "[conveyor]\nspeed = 0.2\ndirection = [0.0, 0.0, 0.0]\n[controller]\nperiod = 0.004\n", "cdir.toml:7: [conveyor] direction:"),
        ("cunk.toml", "[conveyor]\nspeed = 0.2\nbelt = 1\n[controller]\nperiod = 0.004\n", "cunk.toml:7: [conveyor] belt: unknown field"),
        ("cmeas.toml", "[measurement]\n[conveyor]\nspeed = 0.2\n[controller]\nperiod = 0.004\n", "cmeas.toml:5: [measurement]: not used with [conveyor]"),
        ("ccont.toml", "[conveyor]\nspeed = 0.2\n", "ccont.toml:5: [conveyor]: needs a discrete controller"),
        ("sgain.toml", "[controller]\nperiod = 0.004\nlaw = \"servo-ff\"\nservo_gain = -2.0\n", "sgain.toml:8: [controller] servo_gain:"),
        ("sglaw.toml", "[measurement]\n[controller]\nperiod = 0.004\nservo_gain = 10.0\n", "sglaw.toml:8: [controller] servo_gain: only used with law = \"servo-ff\""),
        ("sgbase.toml", "[controller]\nperiod = 0.004\nlaw = \"servo-ff\"\nbaseline_gain = 10.0\n", "sgbase.toml:8: [controller] baseline_gain: only used with law = \"servo-baseline\""),
        ("fblaw.toml", "[measurement]\n[controller]\nperiod = 0.004\nlaw = \"servo-ff\"\nfeedback = \"program\"\n", "fblaw.toml:9: [controller] feedback: only used with law = \"pursuit\""),
        ("fbknown.toml", "[controller]\nperiod = 0.004\nfeedback = \"program\"\n", "fbknown.toml:7: [controller] feedback: only used with [measurement]"),
        ("fbval.toml", "[measurement]\n[controller]\nperiod = 0.004\nfeedback = \"actual\"\n", "fbval.toml:8: [controller] feedback: unknown variant `actual`"),
        ("fflaw.toml", "[measurement]\n[controller]\nperiod = 0.004\nlaw = \"servo-baseline\"\nfeed_forward = \"full\"\n", "fflaw.toml:9: [controller] feed_forward: only used with law = \"pursuit\" or \"servo-ff\""),
        ("ffknown.toml", "[controller]\nperiod = 0.004\nfeed_forward = \"full\"\n", "ffknown.toml:7: [controller] feed_forward: only used with [measurement]"),
        ("ffval.toml", "[measurement]\n[controller]\nperiod = 0.004\nfeed_forward = \"half\"\n", "ffval.toml:8: [controller] feed_forward: unknown variant `half`"),
        ("dccont.toml", "[drive]\nmodel = \"servo2\"\nT = 0.018\nzeta = 0.55\ncompensate = true\n", "dccont.toml:9: [drive] compensate: needs a discrete controller"),
        ("dcideal.toml", "[controller]\nperiod = 0.004\n[drive]\ncompensate = true\n", "dcideal.toml:8: [drive] compensate = true: the drives are ideal"),
        ("dct.toml", "[controller]\nperiod = 0.004\n[drive]\nmodel = \"servo2\"\nT = 0.018\nzeta = 0.55\ncompensate = { T = -1.0, zeta = 0.5 }\n", "dct.toml:11: [drive] compensate.T: -1 s is outside"),
        ("dczeta.toml", "[controller]\nperiod = 0.004\n[drive]\nmodel = \"servo2\"\nT = 0.018\nzeta = 0.55\ncompensate = { T = 0.02 }\n", "dczeta.toml:11: [drive] compensate.zeta: required in the compensation's drive model"),
        ("dclen.toml", "[controller]\nperiod = 0.004\n[drive]\nmodel = \"servo2\"\nT = 0.018\nzeta = 0.55\ncompensate = { T = [0.02, 0.02], zeta = 0.5 }\n", "dclen.toml:11: [drive] compensate.T: expected 1 or 3 values, got 2"),
        ("dcunk.toml", "[controller]\nperiod = 0.004\n[drive]\nmodel = \"servo2\"\nT = 0.018\nzeta = 0.55\ncompensate = { T = 0.02, zeta = 0.5, delay = 1 }\n", "dcunk.toml:11: [drive] compensate: unknown field `delay`, expected `T` or `zeta`"),
        ("dcstr.toml", "[controller]\nperiod = 0.004\n[drive]\nmodel = \"servo2\"\nT = 0.018\nzeta = 0.55\ncompensate = \"yes\"\n", "dcstr.toml:11: [drive] compensate: expected true, false or a drive model"),
        ("drivet.toml", "[controller]\nperiod = 0.004\n[drive]\nmodel = \"servo2\"\nT = [0.018, \"a\", 1]\nzeta = 0.55\n", "drivet.toml:9: [drive] T: expected numbers, not a TOML string"),
        ("amax.toml", "[measurement]\n[estimator]\nadapt_max = 0.5\n[controller]\nperiod = 0.004\n", "amax.toml:7: [estimator] adapt_max:"),
        ("models0.toml", "[measurement]\n[estimator]\nmodels = []\n[controller]\nperiod = 0.004\n", "models0.toml:7: [estimator] models: 1 to 4 jerk densities, got 0"),
        ("models5.toml", "[measurement]\n[estimator]\nmodels = [1e-3, 1e-2, 1e-1, 1.0, 10.0]\n[controller]\nperiod = 0.004\n", "models5.toml:7: [estimator] models: 1 to 4 jerk densities, got 5"),
        ("modelsneg.toml", "[measurement]\n[estimator]\nmodels = [1e-3, -1.0]\n[controller]\nperiod = 0.004\n", "modelsneg.toml:7: [estimator] models:"),
        ("modelsbig.toml", "[measurement]\n[estimator]\nmodels = [1e-3, 1e308]\n[controller]\nperiod = 0.004\n", "modelsbig.toml:7: [estimator] models: 1e308 is outside (0, 1e6]"),
        ("swrate.toml", "[measurement]\n[estimator]\nswitch_rate = -1.0\n[controller]\nperiod = 0.004\n", "swrate.toml:7: [estimator] switch_rate:"),
        ("modelsabg.toml", "[measurement]\n[estimator]\nkind = \"abg\"\nmodels = [1e-3]\n[controller]\nperiod = 0.004\n", "modelsabg.toml:8: [estimator] models: key models does not apply"),
        ("amaxabg.toml", "[measurement]\n[estimator]\nkind = \"abg\"\nadapt_max = 10.0\n[controller]\nperiod = 0.004\n", "amaxabg.toml:8: [estimator] adapt_max: key adapt_max does not apply"),
        // The part's pose is the [target] law's at the trigger: a law not finite there
        // (0/0 at t = 0.2 s) is refused at load, not run as a divergence.
        ("ctrig.toml", "[conveyor]\nspeed = 0.2\ntrigger_time = 0.2\n[controller]\nperiod = 0.004\n", "ctrig.toml:7: [conveyor] trigger_time: the [target] law at t = 0.2 s gives no part pose"),
    ];
    for (name, text, needle) in cases {
        let p = dir.join(name);
        let base = if name == "ctrig.toml" {
            base.replace("\"0.3*t\"", "\"0.3*t + 0/(t - 0.2)\"")
        } else {
            base.to_string()
        };
        std::fs::write(&p, format!("{base}{text}")).unwrap();
        let out = dir.join("out");
        assert_bad_input(
            &["run", p.to_str().unwrap(), "--out", out.to_str().unwrap()],
            needle,
        );
    }
}

/// Conveyor source (examples/scenarios/conveyor_belt.toml): one camera pose at the trigger, then
/// the belt-synchronous estimate from the encoder. After settling the tool follows the part on
/// the belt; the residual error is the camera's error on the trigger pose (a constant offset the
/// encoder cannot correct): with it, rms ≤ |camera error| + 0.5 mm (and ≤ 3 mm); without camera
/// noise, rms ≤ 0.5 mm. The same seed gives the same run.
#[test]
fn conveyor_scenario_follows_the_part_on_the_belt() {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("examples/scenarios/conveyor_belt.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let (a, _) = simulate(&text);
    let (b, _) = simulate(&text);
    assert_eq!(a.rms_error_after_settle_m, b.rms_error_after_settle_m);
    assert_eq!(a.final_error_m, b.final_error_m);
    assert!(!a.target_lost && a.rejected_measurements == 0);

    // The camera's error on the trigger pose, from the same seeded source.
    let sc = load(&text);
    let c = *sc.measured.as_ref().unwrap().conveyor.as_ref().unwrap();
    let pursuit_sim::scenario::TargetSource::Law(law) = &sc.target;
    let at = law.sample(c.params.trigger_time);
    let mut src = c.source(at.position, at.orientation).unwrap();
    let camera_err = loop {
        match src.poll(10.0) {
            Some(pursuit_sim::measurement::ConveyorEvent::Trigger { measurement, .. }) => {
                break (measurement.position - src.truth(measurement.t_measured).position).norm();
            }
            Some(_) => {}
            None => panic!("no trigger"),
        }
    };
    let rms = a.rms_error_after_settle_m.unwrap();
    let (exact, _) = simulate(&text.replace("noise_pos = 0.001", "noise_pos = 0.0"));
    let rms0 = exact.rms_error_after_settle_m.unwrap();
    eprintln!(
        "conveyor: rms after 2 s {:.3} mm (camera error at the trigger {:.3} mm), without camera noise {:.3} mm; settle {:?} s",
        rms * 1e3,
        camera_err * 1e3,
        rms0 * 1e3,
        a.settle_time_s
    );
    assert!(rms <= 0.003, "rms {rms}");
    assert!(
        rms <= camera_err + 5e-4,
        "rms {rms} vs camera error {camera_err}"
    );
    assert!(rms0 <= 5e-4, "rms without camera noise {rms0}");
}

/// `pursuit eval-estimation --pareto --out DIR` (short runs): the table, the verdicts, and the
/// files of both; `--no-limits` records that no limits were given; `--outliers P SIZE` sets
/// the second stream's outliers, and a value out of range is one line and exit 2.
#[test]
fn eval_estimation_cli_writes_the_pareto_files() {
    let dir = std::env::temp_dir().join(format!("pursuit-evalcli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = crate::cli::pursuit(&[
        "eval-estimation",
        "--duration",
        "3",
        "--pareto",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("| class | pursuit | pursuit, program feedback |"),
        "{text}"
    );
    assert!(text.contains("servo-ff front at that accel"), "{text}");
    for name in [
        "eval.json",
        "eval.md",
        "eval.svg",
        "pareto.json",
        "pareto.csv",
        "pareto.md",
    ] {
        assert!(dir.join(name).is_file(), "{name}");
    }
    for class in ["smooth", "throw", "random-jerk"] {
        let svg = std::fs::read_to_string(dir.join(format!("pareto_{class}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("servo-ff over K"),
            "{class}"
        );
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    assert_eq!(json["accel_limits_rad_s2"].as_array().unwrap().len(), 3);
    let free = crate::cli::pursuit(&[
        "eval-estimation",
        "--duration",
        "3",
        "--no-limits",
        "--json",
    ]);
    assert!(free.status.success());
    let json: serde_json::Value = serde_json::from_slice(&free.stdout).unwrap();
    assert!(json["accel_limits_rad_s2"].is_null());
    // Another class of outliers: 5 % at 8σ.
    let other = crate::cli::pursuit(&[
        "eval-estimation",
        "--duration",
        "3",
        "--outliers",
        "0.05",
        "0.008",
        "--json",
    ]);
    assert!(other.status.success());
    let json: serde_json::Value = serde_json::from_slice(&other.stdout).unwrap();
    assert_eq!(json["outliers"]["probability"].as_f64(), Some(0.05));
    assert_eq!(json["outliers"]["size_m"].as_f64(), Some(0.008));
    for bad in [["0.9", "0.01"], ["0.05", "nan"], ["0.05", "0"]] {
        let out = crate::cli::pursuit(&["eval-estimation", "--outliers", bad[0], bad[1]]);
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--outliers") && err.lines().count() == 1,
            "{err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `[estimator] adapt_max` reaches the single-model filter (`models = [q]`): 1 turns the
/// process-noise adaptation off (a plain constant-acceleration filter), which changes the run;
/// both track the paper's target. `models` and `switch_rate` reach the filter too.
#[test]
fn adapt_max_key_sets_the_adaptation_bound() {
    let single = format!("{CAMERA}[estimator]\nmodels = [1e-3]\n");
    let (adaptive, _) = simulate(&paper_measured("", &single, 4.0));
    let fixed_text = format!("{CAMERA}[estimator]\nmodels = [1e-3]\nadapt_max = 1.0\n");
    let (fixed, _) = simulate(&paper_measured("", &fixed_text, 4.0));
    let (a, f) = (
        adaptive.rms_error_after_settle_m.unwrap(),
        fixed.rms_error_after_settle_m.unwrap(),
    );
    eprintln!(
        "adapt_max 1000 (default): rms {:.3} mm; adapt_max 1: rms {:.3} mm",
        a * 1e3,
        f * 1e3
    );
    assert_ne!(a, f, "the key must reach the filter");
    assert!(a < 0.01 && f < 0.01, "{a} {f}");
    let (imm, _) = simulate(&paper_measured("", CAMERA, 4.0));
    let slow = format!("{CAMERA}[estimator]\nswitch_rate = 0.01\n");
    let (imm_slow, _) = simulate(&paper_measured("", &slow, 4.0));
    let i = imm.rms_error_after_settle_m.unwrap();
    assert_ne!(i, a);
    assert_ne!(i, imm_slow.rms_error_after_settle_m.unwrap());
    assert!(i < 0.01, "{i}");
}

/// Issue 14: the default estimator from 10 Hz to 1 kHz camera rates, with jitter (uniform
/// 10 ms) and 5 % random dropouts, 50 ms latency, 1 mm noise: the pursuit law tracks the
/// paper's target, no measurement of these clean streams is rejected, the target is never
/// lost, and the error falls as the rate rises.
#[test]
fn camera_rates_from_10_hz_to_1_khz_with_jitter_and_dropouts() {
    let mut rms = Vec::new();
    for rate in [10.0, 30.0, 100.0, 1000.0] {
        let meas = format!(
            "[measurement]\nrate = {rate:?}\nlatency = 0.05\njitter = 0.01\ndrop_probability = 0.05\nnoise_pos = 0.001\nseed = 3\n"
        );
        let (s, _) = simulate(&paper_measured("", &meas, 8.0));
        let r = s.rms_error_after_settle_m.unwrap();
        eprintln!(
            "{rate} Hz: tool rms {:.3} mm, used {}, rejected {}",
            r * 1e3,
            s.measurements_used,
            s.rejected_measurements
        );
        assert_eq!(s.rejected_measurements, 0, "{rate} Hz");
        assert!(!s.target_lost, "{rate} Hz");
        rms.push(r);
    }
    assert!(rms[0] < 4e-3, "{rms:?}");
    assert!(rms.windows(2).all(|w| w[1] < w[0]), "{rms:?}");
    assert!(rms[3] < 1e-3, "{rms:?}");
}
