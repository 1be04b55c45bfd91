//! `pursuit rsi` against `pursuit rsi-sim` over UDP on 127.0.0.1.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::Receiver;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pursuit_sim::scenario::Scenario;
use serde_json::Value;

use super::server::{
    camera_scenario_path, compare, offline_errors, scenario_path, serve_in_process, start_deg,
    tool_errors,
};
use crate::cli::assert_bad_input;
use crate::common::bin;

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pursuit-rsi-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Start `pursuit rsi` on a free port; returns the child, its address and a thread
/// collecting the rest of its stderr.
fn spawn_server(args: &[&str]) -> (Child, String, JoinHandle<String>) {
    let (child, first, rest, _) = spawn_server_line(args);
    (child, address_after(&first, "listening on udp "), rest)
}

/// Start `pursuit rsi` on a free port; returns the child, the first line it printed
/// (its addresses), a thread collecting all of its stderr, and each further line of it as
/// it comes (to wait for an event without guessing how long it takes).
fn spawn_server_line(args: &[&str]) -> (Child, String, JoinHandle<String>, Receiver<String>) {
    let mut child = Command::new(bin())
        .args(["rsi", "--listen", "127.0.0.1:0"])
        .args(args)
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("runs pursuit rsi");
    let mut err = BufReader::new(child.stderr.take().unwrap());
    // Lines before the one naming the addresses (e.g. what the scenario was given) are
    // kept for the collected stderr.
    let mut first = String::new();
    let mut line = String::new();
    loop {
        let before = first.len();
        if err.read_line(&mut first).unwrap() == 0 {
            break;
        }
        line = first[before..].to_string();
        if line.contains("listening on udp") {
            break;
        }
    }
    let (tx, rx) = std::sync::mpsc::channel();
    let rest = std::thread::spawn(move || {
        let mut s = first;
        let mut l = String::new();
        while err.read_line(&mut l).is_ok_and(|n| n > 0) {
            let _ = tx.send(l.clone());
            s.push_str(&l);
            l.clear();
        }
        s
    });
    (child, line, rest, rx)
}

/// Wait for a line of the server's containing `what` (a guard against a hang, not a
/// timing requirement: the limit is far beyond any load).
fn wait_for_line(lines: &Receiver<String>, what: &str) {
    let guard = Instant::now() + HANG_GUARD;
    loop {
        let left = guard.saturating_duration_since(Instant::now());
        match lines.recv_timeout(left) {
            Ok(l) if l.contains(what) => return,
            Ok(_) => {}
            Err(e) => panic!("no line with {what:?} from pursuit rsi: {e}"),
        }
    }
}

/// How long a process of these tests may take before it is taken for hung and killed:
/// far beyond any load, so that a test never fails for being slow.
const HANG_GUARD: Duration = Duration::from_secs(120);

/// `pursuit rsi-sim` against `addr` in lock-step (each cycle waits for its reply, so the
/// exchange is the same whatever the load), from the scenario's start pose, with `args`.
fn rsi_sim(addr: &str, s: &Scenario, args: &[&str]) -> Command {
    let mut c = Command::new(bin());
    c.args(["rsi-sim", "--connect", addr, &start_arg(s), "--lockstep"])
        .args(args);
    c
}

/// The address printed after `key` in `line`.
fn address_after(line: &str, key: &str) -> String {
    line.split(key)
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .unwrap_or_else(|| panic!("no {key:?} in {line:?}"))
        .to_string()
}

fn start_arg(s: &Scenario) -> String {
    let d = start_deg(s);
    format!(
        "--start-deg={}",
        d.iter()
            .map(|x| format!("{x:.9}"))
            .collect::<Vec<_>>()
            .join(",")
    )
}

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// Wait for a child (kill it and fail if it hangs: see [`HANG_GUARD`]).
fn wait(child: &mut Child, what: &str) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if t0.elapsed() > HANG_GUARD {
            let _ = child.kill();
            panic!("{what} hung: still running after {HANG_GUARD:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn read_trace(path: &Path) -> Vec<(f64, [f64; 6])> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            let mut a = [0.0; 6];
            a.copy_from_slice(&v[1..7]);
            (v[0], a)
        })
        .collect()
}

/// The server over real UDP against the simulated controller in lock-step for 10 s of
/// robot time: every cycle answered with its own IPOC and accepted, the statistics add up,
/// and the robot's path is the offline simulation's. Lock-step makes the exchange the same
/// whatever the load on the machine; reply latencies are the soak's business
/// (docs/rsi.md §7), never a pass/fail figure here.
#[test]
fn rsi_over_udp_for_10_s_tracks_like_the_offline_simulation() {
    let dir = temp_dir("udp");
    let path = scenario_path();
    let scenario = Scenario::from_file(&path).unwrap();
    let (srv_json, sim_json, trace) = (
        dir.join("server.json"),
        dir.join("sim.json"),
        dir.join("trace.csv"),
    );
    let f = |v: &Value, k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
    let (mut server, addr, server_err) = spawn_server(&[
        "--robot",
        "kr30-3",
        "--scenario",
        path.to_str().unwrap(),
        // A1 turns 105° over the 10 s: AXISCORR configured to ±120° (docs/rsi.md).
        "--window-deg",
        "120",
        "--stats-json",
        srv_json.to_str().unwrap(),
    ]);
    let sim = rsi_sim(&addr, &scenario, &["--no-pacing"])
        .args(["--T", "0.018", "--zeta", "0.55", "--cycle-ms", "4"])
        .args(["--window-deg", "120", "--duration", "10"])
        .args(["--stats-json", sim_json.to_str().unwrap()])
        .args(["--trace", trace.to_str().unwrap()])
        .output()
        .expect("runs pursuit rsi-sim");
    let sim_err = String::from_utf8_lossy(&sim.stderr).to_string();
    let status = wait(&mut server, "pursuit rsi");
    let server_err = server_err.join().unwrap();
    println!("{sim_err}{server_err}");
    assert!(sim.status.success(), "{sim_err}");
    assert!(status.success(), "{server_err}");
    let (s, r) = (json(&srv_json), json(&sim_json));

    // The robot's side: every cycle's reply parsed, echoed the cycle's IPOC (a reply with
    // another IPOC is counted late, not accepted) and was applied.
    assert_eq!(f(&r, "cycles"), 2500.0, "{r}");
    assert_eq!(f(&r, "accepted"), 2500.0, "{r}");
    for k in ["missing_replies", "late_replies", "malformed_replies"] {
        assert_eq!(f(&r, k), 0.0, "{k}: {r}");
    }
    assert_eq!(f(&r, "duplicate_replies"), 0.0, "{r}");
    // The server's side: one reply per datagram, the counts add up.
    assert_eq!(f(&s, "cycles"), 2500.0, "{s}");
    assert_eq!(f(&s, "replies"), 2500.0, "{s}");
    assert_eq!(f(&s, "malformed"), 0.0, "{s}");
    assert_eq!(f(&s, "missed_cycles"), 0.0, "{s}");
    assert!(f(&s, "late_replies") <= f(&s, "replies"), "{s}");
    let (p50, p99, max) = (
        f(&s, "reply_latency_p50_us"),
        f(&s, "reply_latency_p99_us"),
        f(&s, "reply_latency_max_us"),
    );
    assert!(0.0 < p50 && p50 <= p99 && p99 <= max, "{s}");
    assert_eq!(s["exit_reason"], "the robot stopped sending");

    // Tracking: the tool error of the robot's trace vs the offline simulation.
    let live = tool_errors(&scenario, &read_trace(&trace));
    let (off, summary) = offline_errors(&scenario);
    let (rms_live, rms_off, max_diff, n) = compare(&live, &off, 1.0);
    println!(
        "rsi over UDP vs offline, t >= 1 s ({n} cycles): rms |e| {rms_live:.6e} vs \
         {rms_off:.6e} m, max difference {max_diff:.3e} m; server: rms after settling \
         {} m, max after settling {} m (offline {:?}), final {} m (offline {:.6e})",
        s["error_rms_after_settle_m"],
        s["error_max_after_settle_m"],
        summary.max_error_after_settle_m,
        s["error_final_m"],
        summary.final_error_m
    );
    assert!(n >= 2240, "{n}");
    assert!(max_diff < 1e-4, "{max_diff}");
    assert!((rms_live - rms_off).abs() < 1e-5);
    let off_max = summary.max_error_after_settle_m.unwrap();
    assert!((f(&s, "error_max_after_settle_m") - off_max).abs() < 1e-4);
    assert!((f(&s, "error_final_m") - summary.final_error_m).abs() < 1e-4);
    // Over UDP the exchange is the in-process one, cycle for cycle (the trace is printed to
    // 1e-6 deg, under 0.1 µm of tool motion).
    let (inproc, _) = serve_in_process(&scenario, 2500);
    assert_eq!(live.len(), inproc.len());
    let worst = live
        .iter()
        .zip(&inproc)
        .map(|(a, b)| (a.1 - b.1).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "UDP vs in-process: {worst} m");
}

/// A camera's measurements over UDP (`pursuit live-send`, the scenario's 30 Hz / 50 ms /
/// 1 mm model) drive the robot through `pursuit rsi --measurements`: every line arrives and
/// parses, the estimator uses them, every cycle is answered, and the tool converges on the
/// true target. The path is timed by the wall clock (the measurements' UNIX times), so
/// how closely it tracks under load is not asserted here: the same path on a simulated
/// clock equals the offline simulation in
/// `server::live_measurements_over_rsi_equal_the_offline_simulation`.
#[test]
fn rsi_with_live_camera_measurements_tracks_the_target() {
    let dir = temp_dir("camera");
    let path = camera_scenario_path();
    let scenario = Scenario::from_file(&path).unwrap();
    let (srv_json, sim_json, trace) = (
        dir.join("server.json"),
        dir.join("sim.json"),
        dir.join("trace.csv"),
    );
    let (mut server, first, server_err, _) = spawn_server_line(&[
        "--measurements",
        "127.0.0.1:0",
        "--robot",
        "kr30-3",
        "--scenario",
        path.to_str().unwrap(),
        "--window-deg",
        "120",
        "--stats-json",
        srv_json.to_str().unwrap(),
    ]);
    let rsi_addr = address_after(&first, "listening on udp ");
    let meas_addr = address_after(&first, "measurements on udp ");
    let sender = Command::new(bin())
        .args([
            "live-send",
            "--to",
            &meas_addr,
            "--scenario",
            path.to_str().unwrap(),
        ])
        // Measurements for longer than the robot's 6 s: the target is never lost during
        // the run (the estimator declares a loss 1 s after the last measurement; with the
        // kr30-3's acceleration limits the stop ramp then reaches rest within the run).
        .args(["--duration", "7"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("runs pursuit live-send");
    let sim = rsi_sim(&rsi_addr, &scenario, &[])
        .args(["--T", "0.018", "--zeta", "0.55", "--cycle-ms", "4"])
        .args(["--window-deg", "120", "--duration", "6"])
        .args(["--stats-json", sim_json.to_str().unwrap()])
        .args(["--trace", trace.to_str().unwrap()])
        .output()
        .expect("runs pursuit rsi-sim");
    let sent = sender.wait_with_output().unwrap();
    let sent_err = String::from_utf8_lossy(&sent.stderr).to_string();
    let status = wait(&mut server, "pursuit rsi");
    let server_err = server_err.join().unwrap();
    println!(
        "{}{server_err}{sent_err}",
        String::from_utf8_lossy(&sim.stderr)
    );
    assert!(sim.status.success() && sent.status.success() && status.success());
    let (s, r) = (json(&srv_json), json(&sim_json));
    let u = |v: &Value, k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"));
    // Every cycle answered and accepted (lock-step), one reply per datagram.
    assert_eq!(u(&r, "cycles"), 1500, "{r}");
    assert_eq!(u(&r, "accepted"), 1500, "{r}");
    assert_eq!(u(&s, "replies"), 1500, "{s}");
    // Every line the sender sent arrived and parsed (loopback), and the counts add up.
    let lines_sent: u64 = sent_err
        .split("live-send: ")
        .filter_map(|r| r.split(" lines").next()?.trim().parse().ok())
        .next()
        .unwrap_or_else(|| panic!("no line count in {sent_err:?}"));
    assert_eq!(u(&s, "measurement_lines"), lines_sent, "{s}");
    assert_eq!(u(&s, "malformed_measurement_lines"), 0, "{s}");
    assert_eq!(u(&s, "measurement_queue_overflow"), 0, "{s}");
    let (used, rejected) = (u(&s, "measurements_used"), u(&s, "measurements_rejected"));
    assert!(used > 0 && used + rejected <= lines_sent, "{s}");
    assert_eq!(s["stop_cause"], Value::Null, "{s}");

    // The tool closes on the true target (the law at the trace's UNIX time): the start
    // pose is 0.1 m off, the end far closer.
    let epoch: f64 = sent_err
        .split("time zero of the law at UNIX ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("no epoch in {sent_err:?}"));
    let rows: Vec<(f64, [f64; 6])> = std::fs::read_to_string(&trace)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            let mut a = [0.0; 6];
            a.copy_from_slice(&v[1..7]);
            (v[7] - epoch, a)
        })
        .collect();
    let live = tool_errors(&scenario, &rows);
    let during: Vec<f64> = live
        .iter()
        .filter(|(t, _)| (2.0..4.5).contains(t))
        .map(|x| x.1)
        .collect();
    let rms = (during.iter().map(|e| e * e).sum::<f64>() / during.len().max(1) as f64).sqrt();
    println!("rsi with live camera measurements, 2 s to 4.5 s: rms |e| {rms:.6e} m");
    assert!(!during.is_empty());
    assert!(rms < 0.05, "{rms}");
}

/// `pursuit identify` reads a `pursuit rsi --log` directly: from the pursuit's own motion it
/// recovers the simulated robot's servo (T, ζ) and the cycle between a reply and its use.
#[test]
fn identify_recovers_the_servo_from_an_rsi_log() {
    let dir = temp_dir("identify");
    let path = scenario_path();
    let scenario = Scenario::from_file(&path).unwrap();
    let log = dir.join("log.csv");
    let (mut server, addr, server_err) = spawn_server(&[
        "--robot",
        "kr30-3",
        "--scenario",
        path.to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
    ]);
    let sim = rsi_sim(
        &addr,
        &scenario,
        &[
            "--no-pacing",
            "--duration",
            "3",
            "--T",
            "0.03",
            "--zeta",
            "0.6",
        ],
    )
    .stderr(Stdio::null())
    .status()
    .expect("runs pursuit rsi-sim");
    assert!(sim.success());
    let status = wait(&mut server, "pursuit rsi");
    let err = server_err.join().unwrap();
    assert!(status.success(), "{err}");
    // The wrist (A4..A6) does not move in a position task that holds it (wrist first): the
    // first of them is refused by name, then they are left out.
    let out = Command::new(bin())
        .args(["identify", log.to_str().unwrap()])
        .output()
        .unwrap();
    let msg = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{msg}");
    assert!(
        msg.contains("joint 4 (columns 13 ak4, 7 a4): no excitation"),
        "{msg}"
    );
    let out = Command::new(bin())
        .args([
            "identify",
            log.to_str().unwrap(),
            "--joints",
            "1,2,3",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    for j in v["joints"].as_array().unwrap() {
        let (t, z, d) = (
            j["T"].as_f64().unwrap(),
            j["zeta"].as_f64().unwrap(),
            j["delay_s"].as_f64().unwrap(),
        );
        assert!((t / 0.03 - 1.0).abs() < 0.05, "{v}");
        assert!((z / 0.6 - 1.0).abs() < 0.05, "{v}");
        assert!((d - 0.004).abs() < 1e-9, "one cycle: {v}");
    }
}

/// The reply's names follow the options (dialect, SENTYPE, correction element); a robot
/// configured for other names accepts no reply and stops RSI after 100 cycles, as a real
/// controller with `Timeout = 100` would.
#[test]
fn reply_names_follow_the_options_and_a_mismatch_stops_rsi() {
    let dir = temp_dir("tags");
    let path = scenario_path();
    let scenario = Scenario::from_file(&path).unwrap();
    let sim_json = dir.join("sim.json");
    let run = |server_tags: &[&str], robot_tags: &[&str]| -> (Option<i32>, Value) {
        let mut args = vec!["--robot", "kr30-3", "--scenario", path.to_str().unwrap()];
        args.extend_from_slice(server_tags);
        let (mut server, addr, server_err) = spawn_server(&args);
        let sim = rsi_sim(&addr, &scenario, &["--no-pacing", "--duration", "1"])
            .args(robot_tags)
            .args(["--stats-json", sim_json.to_str().unwrap()])
            .output()
            .expect("runs pursuit rsi-sim");
        let status = wait(&mut server, "pursuit rsi");
        let server_err = server_err.join().unwrap();
        assert!(status.success(), "{server_err}");
        (sim.status.code(), json(&sim_json))
    };
    let custom = ["--tags", "akorr", "--sen-type", "MySensor"];
    let (code, r) = run(&custom, &custom);
    assert_eq!(code, Some(0), "{r}");
    assert_eq!(r["accepted"].as_u64(), Some(250), "{r}");
    assert_eq!(r["type_mismatch"].as_u64(), Some(0), "{r}");
    let (code, r) = run(&["--axis-tag", "AK"], &["--axis-tag", "AKorr"]);
    assert_eq!(code, Some(1), "{r}");
    assert_eq!(r["accepted"].as_u64(), Some(0), "{r}");
    assert_eq!(r["malformed_replies"].as_u64(), Some(100), "{r}");
    assert_eq!(r["stopped_after_late"].as_u64(), Some(100), "{r}");
}

/// Ctrl-C (SIGINT) or a service manager's SIGTERM: a smooth stop, then hold.
#[test]
fn rsi_ctrl_c_or_sigterm_brings_the_robot_to_rest_smoothly() {
    for signal in ["INT", "TERM"] {
        ctrl_c_or_sigterm_stops_smoothly(signal);
    }
}

// Per-axis differences: indices read like the formulas.
#[allow(clippy::needless_range_loop)]
fn ctrl_c_or_sigterm_stops_smoothly(signal: &str) {
    let dir = temp_dir(&format!("sig{signal}"));
    let path = scenario_path();
    let scenario = Scenario::from_file(&path).unwrap();
    let (srv_json, trace) = (dir.join("server.json"), dir.join("trace.csv"));
    let log = dir.join("server_log.csv");
    let (mut server, first, server_err, lines) = spawn_server_line(&[
        "--robot",
        "kr30-3",
        "--scenario",
        path.to_str().unwrap(),
        "--stats-json",
        srv_json.to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
    ]);
    let addr = address_after(&first, "listening on udp ");
    // Lock-step on the real-time schedule: the signal comes while the robot moves,
    // whenever the machine lets it, and the run is long enough to come to rest after it.
    let mut sim = rsi_sim(&addr, &scenario, &["--duration", "8"])
        .args(["--trace", trace.to_str().unwrap()])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_line(&lines, "start pose latched");
    std::thread::sleep(Duration::from_millis(1000));
    let kill = Command::new("kill")
        .args([&format!("-{signal}"), &server.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    assert!(wait(&mut sim, "pursuit rsi-sim").success());
    let status = wait(&mut server, "pursuit rsi");
    let err = server_err.join().unwrap();
    assert!(status.success(), "{err}");
    assert!(err.contains("stop requested (Ctrl-C or SIGTERM)"), "{err}");
    let s = json(&srv_json);
    assert_eq!(s["stop_cause"], "requested", "{s}");
    let stop_at = s["stop_at_s"].as_f64().unwrap();
    let stopped_at = s["stopped_at_s"].as_f64().unwrap();
    // The stop ramp's length is the program's (robot time, from the IPOC), not the
    // machine's.
    assert!(stop_at > 0.0 && stopped_at - stop_at < 1.0, "{s}");
    assert!(
        stopped_at < 7.0,
        "the run ended before the robot came to rest: {s}"
    );
    // The robot's trace: at rest at the end, the deceleration bounded (the program's per
    // joint, + 12.6 % servo overshoot), no jump.
    let tr = read_trace(&trace);
    let k0 = (stop_at / 0.004) as usize + 5;
    let h = 0.004;
    let (mut a_max, mut v_end) = ([0.0f64; 6], 0.0f64);
    for k in k0..tr.len() - 1 {
        for i in 0..6 {
            let a = (tr[k + 1].1[i] - 2.0 * tr[k].1[i] + tr[k - 1].1[i]) / (h * h);
            a_max[i] = a_max[i].max(a.abs());
            if k + 50 >= tr.len() {
                v_end = v_end.max(((tr[k + 1].1[i] - tr[k].1[i]) / h).abs());
            }
        }
    }
    // Each joint at most at its acceleration limit (kr30-3: v_max/0.4 s), + 12.6 %.
    let limits = super::server::stop_decels_deg(&scenario, 100.0);
    for i in 0..6 {
        assert!(
            a_max[i] < limits[i] * 1.14,
            "A{}: deceleration {} deg/s² (limit {})",
            i + 1,
            a_max[i],
            limits[i]
        );
    }
    assert!(v_end < 0.05, "still moving at {v_end} deg/s");

    // The server's own per-cycle log: one row per reply, IPOC rising by 4 ms, the tracking
    // error while pursuing, then the stop ramp and the hold.
    let text = std::fs::read_to_string(&log).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len() as u64, s["replies"].as_u64().unwrap(), "{s}");
    assert_eq!(rows.len(), tr.len(), "one reply per robot cycle");
    assert_eq!(s["log_records_dropped"], 0, "{s}");
    assert!(rows.iter().all(|r| r.len() == 17));
    let ipocs: Vec<u64> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
    assert!(ipocs.windows(2).all(|w| w[1] == w[0] + 4));
    let phases: Vec<&str> = rows.iter().map(|r| r[16]).collect();
    assert_eq!(phases[0], "tracking");
    assert_eq!(*phases.last().unwrap(), "holding");
    assert!(phases.contains(&"stopping"));
    let tracked = rows.iter().filter(|r| !r[15].is_empty()).count();
    assert_eq!(tracked as u64, s["tracked_cycles"].as_u64().unwrap(), "{s}");
    // AIPos in the log is the robot's trace (the same cycles).
    let last = rows.last().unwrap();
    let a1: f64 = last[3].parse().unwrap();
    assert!((a1 - tr.last().unwrap().1[0]).abs() < 0.01, "{a1}");
}

/// `pursuit rsi` fills in what RSI implies where the scenario does not say it (period =
/// the 4 ms cycle, position hold, differenced q̇), says so, and serves; an error later in
/// such a file still names its own line.
mod options;
