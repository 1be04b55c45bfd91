//! `pursuit rsi` and `pursuit rsi-sim` options over UDP: what RSI implies, a run that never
//! starts, missing replies, a robot without ASPos, the tip, bad arguments.

#[allow(unused_imports)]
use super::*;

#[test]
fn rsi_fills_in_what_rsi_implies() {
    let dir = temp_dir("implies");
    let text = std::fs::read_to_string(scenario_path()).unwrap();
    let bare: String = text
        .lines()
        .filter(|l| {
            let l = l.trim_start();
            !(l.starts_with("period") || l.starts_with("hold") || l.starts_with("velocity"))
        })
        .map(|l| format!("{l}\n"))
        .collect();
    let path = dir.join("bare.toml");
    std::fs::write(&path, &bare).unwrap();
    let scenario = Scenario::from_file(&scenario_path()).unwrap();
    let (mut server, addr, err) = spawn_server(&[
        "--robot",
        "kr30-3",
        "--scenario",
        path.to_str().unwrap(),
        "--window-deg",
        "120",
    ]);
    let sim = rsi_sim(&addr, &scenario, &["--no-pacing", "--duration", "0.4"])
        .args(["--window-deg", "120"])
        .output()
        .unwrap();
    let status = wait(&mut server, "pursuit rsi");
    let err = err.join().unwrap();
    assert!(sim.status.success() && status.success(), "{err}");
    assert!(
        err.contains("RSI implies [controller] period = 0.004, hold = \"position\", velocity = \"difference\""),
        "{err}"
    );
    // A bad key after [controller]: its line in the file as written.
    let bad = bare.replace("[drive]", "[drive]\nbogus = 1");
    let line = bad.lines().position(|l| l == "bogus = 1").unwrap() + 1;
    let bad_path = dir.join("bad.toml");
    std::fs::write(&bad_path, &bad).unwrap();
    assert_bad_input(
        &[
            "rsi",
            "--listen",
            "127.0.0.1:0",
            "--robot",
            "kr30-3",
            "--scenario",
            bad_path.to_str().unwrap(),
        ],
        &format!("bad.toml:{line}:"),
    );
}

/// A run that never starts is a failure with a clear line: no datagram at all within
/// `--first-timeout`, or datagrams none of which is usable (a loud warning within the first
/// cycles, not only at exit).
#[test]
fn a_run_that_never_starts_exits_non_zero_with_a_clear_line() {
    let path = scenario_path();
    let sc = path.to_str().unwrap();
    let (mut server, _addr, err) = spawn_server(&[
        "--robot",
        "kr30-3",
        "--scenario",
        sc,
        "--first-timeout",
        "0.3",
    ]);
    let status = wait(&mut server, "pursuit rsi");
    let err = err.join().unwrap();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains("no RSI run started (no datagram within --first-timeout"),
        "{err}"
    );

    // Datagrams with the wrong names (no AIPos the server knows): 40 of them.
    let (mut server, addr, err) = spawn_server(&[
        "--robot",
        "kr30-3",
        "--scenario",
        sc,
        "--idle-timeout",
        "0.5",
    ]);
    let robot = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    robot.connect(&addr).unwrap();
    for k in 0..40u64 {
        let d = format!(
            "<Rob Type=\"KUKA\"><Joints A1=\"0\" A2=\"-90\" A3=\"90\" A4=\"0\" A5=\"90\" \
             A6=\"0\"/><IPOC>{}</IPOC></Rob>",
            1000 + 4 * k
        );
        robot.send(d.as_bytes()).unwrap();
    }
    let status = wait(&mut server, "pursuit rsi");
    let err = err.join().unwrap();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("WARNING: 25 datagrams from"), "{err}");
    assert!(err.contains("none usable"), "{err}");
    assert!(
        err.contains("no RSI run started (the robot stopped sending; 40 datagrams"),
        "{err}"
    );
}

/// The simulated controller counts a cycle without a reply as late and stops RSI after
/// `--max-late` of them, as a real one does (cycles are counted, not seconds).
#[test]
fn rsi_sim_stops_after_100_missing_replies() {
    // A "server" that never answers.
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = silent.local_addr().unwrap().to_string();
    let dir = temp_dir("timeout");
    let stats = dir.join("sim.json");
    let out = Command::new(bin())
        .args(["rsi-sim", "--connect", &addr, "--duration", "5"])
        .args(["--stats-json", stats.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("RSI STOPPED after 100 late replies"), "{err}");
    let r = json(&stats);
    assert_eq!(r["missing_replies"], 100, "{r}");
    assert_eq!(r["stopped_after_late"], 100, "{r}");
    assert_eq!(r["accepted"], 0, "{r}");
    // The datagrams really went out: 100 of them are waiting at the silent socket.
    silent.set_nonblocking(true).unwrap();
    let mut buf = [0u8; 4096];
    let mut got = 0;
    while silent.recv(&mut buf).is_ok() {
        got += 1;
    }
    assert_eq!(got, 100);
}

/// `pursuit rsi --robot URDF --tip LINK` against `pursuit rsi-sim` for 0.4 s with a
/// sagging servo (AIPos 0.59° / 0.90° below the command on A2 / A3): it serves every cycle
/// from the commanded start pose, and the error never rises above its start value; a tip
/// other than the scenario's is a one-line error, exit code 2.
/// Over UDP: `pursuit rsi-sim --no-aspos` (AIPos, Delay, IPOC only) with the IPOC as a
/// cycle counter (`--ipoc-step 1`): the server latches the first AIPos, says so, detects the
/// step and tracks the example scenario for 2 s.
#[test]
fn rsi_over_udp_without_aspos_and_a_cycle_counter_tracks() {
    let dir = temp_dir("noaspos");
    let path = scenario_path();
    let scenario = Scenario::from_file(&path).unwrap();
    let (srv_json, sim_json) = (dir.join("server.json"), dir.join("sim.json"));
    let (mut server, addr, server_err) = spawn_server(&[
        "--robot",
        "kr30-3",
        "--scenario",
        path.to_str().unwrap(),
        "--window-deg",
        "120",
        "--stats-json",
        srv_json.to_str().unwrap(),
    ]);
    let sim = rsi_sim(&addr, &scenario, &["--no-pacing", "--no-aspos"])
        .args(["--ipoc-step", "1", "--T", "0.018", "--zeta", "0.55"])
        .args(["--window-deg", "120", "--duration", "2"])
        .args(["--stats-json", sim_json.to_str().unwrap()])
        .output()
        .expect("runs pursuit rsi-sim");
    let sim_err = String::from_utf8_lossy(&sim.stderr).to_string();
    let status = wait(&mut server, "pursuit rsi");
    let server_err = server_err.join().unwrap();
    println!("{sim_err}{server_err}");
    assert!(sim.status.success(), "{sim_err}");
    assert!(status.success(), "{server_err}");
    assert!(server_err.contains("AIPos"), "{server_err}");
    let s = json(&srv_json);
    assert_eq!(s["malformed"].as_f64(), Some(0.0), "{s}");
    assert_eq!(s["ipoc_units_per_cycle"].as_f64(), Some(1.0), "{s}");
    assert_eq!(s["missed_cycles"].as_f64(), Some(0.0), "{s}");
    assert!(s["cycles"].as_f64().unwrap() >= 499.0, "{s}");
    // The example scenario's target starts 0.1 m from the tool: by 2 s it is tracked.
    let e = s["error_final_m"].as_f64().unwrap();
    assert!(e > 0.0 && e < 5e-3, "{s}");
}

#[test]
fn rsi_takes_the_tip_and_refuses_a_mismatch() {
    use crate::rsi::server::{ur5_scenario, ur5_scenario_text, ur5_tool, UR5_START};
    let dir = temp_dir("tip");
    let path = dir.join("ur5.toml");
    let start = UR5_START;
    std::fs::write(&path, ur5_scenario_text(&start, ur5_tool(&start), "", 5.0)).unwrap();
    let scenario = ur5_scenario(&start, ur5_tool(&start), "", 5.0);
    let urdf = crate::common::data("pinocchio/ur5_robot.urdf");
    let (urdf, sc) = (urdf.to_str().unwrap(), path.to_str().unwrap());
    let (srv_json, sim_json) = (dir.join("server.json"), dir.join("sim.json"));
    let (mut server, addr, server_err) = spawn_server(&[
        "--robot",
        urdf,
        "--tip",
        "tool0",
        "--scenario",
        sc,
        "--idle-timeout",
        "2",
        "--stats-json",
        srv_json.to_str().unwrap(),
    ]);
    // Lock-step: the exchange does not depend on the machine's load.
    let sim = Command::new(bin())
        .args(["rsi-sim", "--connect", &addr, "--robot", urdf])
        .args(["--lockstep", "--no-pacing"])
        .arg(start_arg(&scenario))
        .args([
            "--duration",
            "0.4",
            "--actual-offset-deg=0,-0.59,-0.9,0,0,0",
        ])
        .args(["--stats-json", sim_json.to_str().unwrap()])
        .output()
        .expect("runs pursuit rsi-sim");
    let sim_err = String::from_utf8_lossy(&sim.stderr).to_string();
    let status = wait(&mut server, "pursuit rsi");
    let server_err = server_err.join().unwrap();
    println!("{sim_err}{server_err}");
    assert!(sim.status.success(), "{sim_err}");
    assert!(status.success(), "{server_err}");
    let (s, r) = (json(&srv_json), json(&sim_json));
    assert_eq!(s["cycles"].as_f64(), Some(100.0), "{s}");
    assert_eq!(r["cycles"].as_f64(), Some(100.0), "{r}");
    let latched: Vec<f64> = s["start_deg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (a, b) in latched.iter().zip(start) {
        assert!((a - b.to_degrees()).abs() < 1e-6, "{latched:?}");
    }
    // |e| at the start is the sag's (13.5 mm); the server's largest tracked |e| is no more.
    let sagged: Vec<(f64, [f64; 6])> = vec![(
        0.0,
        [0.0, -0.59, -0.9, 0.0, 0.0, 0.0]
            .iter()
            .zip(start)
            .map(|(o, q)| q.to_degrees() + o)
            .collect::<Vec<_>>()
            .try_into()
            .unwrap(),
    )];
    let e0 = tool_errors(&scenario, &sagged)[0].1;
    let e_max = s["error_max_m"].as_f64().unwrap();
    println!("rsi --tip tool0, sagging servo: |e| at start {e0:.6} m, max {e_max:.6} m");
    assert!(e0 > 0.005 && e_max <= e0 + 1e-6, "{e0} {e_max}");

    let base = ["rsi", "--listen", "127.0.0.1:0", "--robot", urdf];
    assert_bad_input(
        &[base.as_slice(), &["--tip", "ee_link", "--scenario", sc]].concat(),
        "--tip ee_link: ",
    );
    assert_bad_input(
        &[base.as_slice(), &["--tip", "ee_link", "--scenario", sc]].concat(),
        "ends the chain at 'tool0' ([robot] tip)",
    );
    assert_bad_input(
        &[base.as_slice(), &["--tip", "no_link", "--scenario", sc]].concat(),
        "unknown link 'no_link'",
    );
}

#[test]
fn bad_rsi_arguments_give_one_line_and_exit_2() {
    let scen = scenario_path();
    let sc = scen.to_str().unwrap();
    let dir = temp_dir("bad");
    let cont = dir.join("continuous.toml");
    std::fs::write(
        &cont,
        std::fs::read_to_string(&scen)
            .unwrap()
            .replace("period = 0.004", "period = 0.0")
            .replace("delay = 1\n", "")
            .replace("velocity = \"difference\"\n", ""),
    )
    .unwrap();
    let base = ["rsi", "--listen", "127.0.0.1:0", "--robot", "kr30-3"];
    let with = |extra: &[&'static str]| -> Vec<&str> {
        let mut v: Vec<&str> = base.to_vec();
        v.extend_from_slice(extra);
        v
    };
    assert_bad_input(
        &[
            "rsi",
            "--listen",
            "nonsense",
            "--robot",
            "kr30-3",
            "--scenario",
            sc,
        ],
        "--listen nonsense: cannot bind",
    );
    assert_bad_input(
        &[
            "rsi",
            "--listen",
            "127.0.0.1:0",
            "--robot",
            "kr30-3-transport",
            "--scenario",
            sc,
        ],
        "is not the robot of",
    );
    assert_bad_input(
        &[
            "rsi",
            "--listen",
            "127.0.0.1:0",
            "--robot",
            "kr99",
            "--scenario",
            sc,
        ],
        "unknown robot 'kr99'",
    );
    assert_bad_input(
        &[
            "rsi",
            "--listen",
            "127.0.0.1:0",
            "--robot",
            "kr30-3",
            "--scenario",
            cont.to_str().unwrap(),
        ],
        "hold = \"position\"",
    );
    assert_bad_input(&with(&["--scenario", "/nonexistent.toml"]), "cannot read");
    let mut v = with(&["--window-deg", "10,20"]);
    v.extend_from_slice(&["--scenario", sc]);
    assert_bad_input(&v, "--window-deg: expected 1 or 6 values, got 2");
    let mut v = with(&["--idle-timeout", "0"]);
    v.extend_from_slice(&["--scenario", sc]);
    assert_bad_input(&v, "--idle-timeout: must be positive");
    assert_bad_input(
        &[
            "rsi-sim",
            "--connect",
            "127.0.0.1:1",
            "--start-deg",
            "1,2,3",
        ],
        "--start-deg: expected 6 values",
    );
    assert_bad_input(
        &[
            "rsi-sim",
            "--connect",
            "127.0.0.1:1",
            "--start-deg=0,-150,90,0,0,0",
        ],
        "a2 = -150 deg is outside its limits",
    );
    assert_bad_input(
        &["rsi-sim", "--connect", "127.0.0.1:1", "--cycle-ms", "0"],
        "invalid value '0' for '--cycle-ms <CYCLE_MS>': 0 is not in 1..=1000",
    );
    assert_bad_input(&["rsi-sim", "--connect", "nowhere"], "--connect nowhere");
    assert_bad_input(
        &[
            "rsi-sim",
            "--connect",
            "127.0.0.1:1",
            "--actual-offset-deg=0,-0.6",
        ],
        "--actual-offset-deg: expected 1 or 6 values, got 2",
    );
    assert_bad_input(
        &["rsi-sim", "--connect", "127.0.0.1:1", "--axis-tag", "1AK"],
        "--axis-tag '1AK': not a valid XML element name",
    );
    assert_bad_input(
        &[base.as_slice(), &["--scenario", sc, "--sen-type", "a\"b"]].concat(),
        "--sen-type 'a\"b': not a valid attribute value",
    );
    assert_bad_input(
        &["rsi-sim", "--connect", "127.0.0.1:1", "--cpu", "4096"],
        "--cpu 4096: no such CPU",
    );
    assert_bad_input(
        &[base.as_slice(), &["--scenario", sc, "--cpu", "4096"]].concat(),
        "--cpu 4096: no such CPU",
    );
    assert_bad_input(
        &[
            base.as_slice(),
            &["--scenario", sc, "--measurements", "nonsense"],
        ]
        .concat(),
        "--measurements nonsense: cannot bind",
    );
    assert_bad_input(
        &["rsi-sim", "--connect", "127.0.0.1:1", "--T=-1"],
        "--T/--zeta",
    );
}
