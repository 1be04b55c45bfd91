//! Replays: frame count and size, the stick figure on the kinematics' joint frames, the GIF's
//! frames equal to the drawn stills, deterministic bytes, recorded runs (trace.csv, rsi --log).

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Rotation3, Vector3};
use pursuit_core::kinematics::forward_kinematics;
use pursuit_core::{Data, Model, MAX_DOF};
use pursuit_sim::output::{run_to_dir_with, RunOutputs};
use pursuit_sim::replay::{colors, Replay, ReplayOptions, ReplaySample, ReplayTrack, View};
use pursuit_sim::scenario::{LoadOptions, Scenario};

use crate::common::bin;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pursuit-replay-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The paper's adaptive case, shortened to `duration` seconds.
fn paper_scenario(duration: f64) -> Scenario {
    let text = format!(
        r#"
[robot]
preset = "kr30-3-transport"
[target]
position = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]
[initial]
offset = [0.0, 0.0, 0.8]
[controller]
xi = 0.8
period = 0.0
lambda = {{ mode = "adaptive", min = 3.0, max = 21.0, rate = 80.0, initial = 12.0 }}
[drive]
model = "servo2"
T = 0.018
zeta = 0.55
[sim]
duration = {duration:?}
step = 0.0005
trace_every = 0.002
"#
    );
    Scenario::from_str(
        &text,
        "<test>",
        "paper",
        &LoadOptions {
            base_dir: PathBuf::new(),
        },
    )
    .unwrap()
}

/// A decoded GIF: its size and every frame composited onto the canvas (RGB).
struct Decoded {
    width: usize,
    height: usize,
    frames: Vec<Vec<u8>>,
}

fn decode_gif(path: &Path) -> Decoded {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::Indexed);
    let mut dec = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let (w, h) = (dec.width() as usize, dec.height() as usize);
    let palette = dec.global_palette().unwrap().to_vec();
    let mut canvas = vec![0u8; w * h * 3];
    let mut frames = Vec::new();
    while let Some(f) = dec.read_next_frame().unwrap() {
        assert_eq!(f.dispose, gif::DisposalMethod::Keep);
        for y in 0..f.height as usize {
            for x in 0..f.width as usize {
                let i = f.buffer[y * f.width as usize + x];
                if Some(i) == f.transparent {
                    continue;
                }
                let at = 3 * ((y + f.top as usize) * w + x + f.left as usize);
                canvas[at..at + 3].copy_from_slice(&palette[3 * i as usize..3 * i as usize + 3]);
            }
        }
        frames.push(canvas.clone());
    }
    Decoded {
        width: w,
        height: h,
        frames,
    }
}

fn decode_png(path: &Path) -> (usize, usize, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0u8; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width as usize, info.height as usize, buf)
}

fn pixel(img: &[u8], w: usize, (x, y): (i32, i32)) -> [u8; 3] {
    let at = 3 * (y as usize * w + x as usize);
    [img[at], img[at + 1], img[at + 2]]
}

/// A drawing colour as RGB bytes.
macro_rules! rgb {
    ($c:expr) => {{
        let c = $c;
        [c.0, c.1, c.2]
    }};
}

#[test]
fn a_run_writes_a_replay_with_the_frames_and_size_asked() {
    let dir = tmp("count");
    let scenario = paper_scenario(2.0);
    let outputs = RunOutputs {
        replay: Some(ReplayOptions {
            width: 320,
            height: 240,
            fps: 10.0,
            ..ReplayOptions::default()
        }),
        frames: true,
        still_at: Some(1.0),
    };
    let (_, written) = run_to_dir_with(&scenario, &dir, &outputs).unwrap();
    let written = written.unwrap();
    // 2 s at 10 frames per second, both ends included
    assert_eq!(written.frames, 21);
    let gif = decode_gif(&dir.join("replay.gif"));
    assert_eq!((gif.width, gif.height), (320, 240));
    assert_eq!(gif.frames.len(), 21);
    let pngs = std::fs::read_dir(dir.join("replay_frames"))
        .unwrap()
        .count();
    assert_eq!(pngs, 21);
    let (w, h, _) = decode_png(&dir.join("replay_t1.png"));
    assert_eq!((w, h), (320, 240));
    // the run's own outputs are all still there
    for f in ["trace.csv", "summary.json", "error.png"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    // each GIF frame, composited, is the PNG frame drawn at its time, exactly on every pixel
    // of one of the drawing's colours (elsewhere: anti-aliased edges, through the palette)
    let exact: Vec<[u8; 3]> = colors::ALL.iter().map(|c| rgb!(c)).collect();
    for k in [0, 1, 10, 20] {
        let (_, _, png) = decode_png(&dir.join(format!("replay_frames/frame_{k:04}.png")));
        let mut checked = 0;
        for (a, b) in png.chunks_exact(3).zip(gif.frames[k].chunks_exact(3)) {
            if exact.iter().any(|e| e == a) {
                assert_eq!(a, b, "frame {k}");
                checked += 1;
            }
        }
        assert!(checked > w * h / 2, "frame {k}: {checked} pixels compared");
    }
}

#[test]
fn a_long_run_is_sped_up_to_the_longest_replay() {
    let model = Model::preset("kr30-3-transport").unwrap();
    let mut track = ReplayTrack::new(3, 2000);
    for i in 0..=4000 {
        let t = i as f64 * 0.01;
        let mut q = [0.0; MAX_DOF];
        q[..3].copy_from_slice(&[0.02 * t, -1.2, 1.1]);
        track.push(ReplaySample {
            t,
            q,
            target: None,
            target_orientation: None,
            e_norm: None,
            sigma_min: None,
        });
    }
    let opts = ReplayOptions {
        width: 200,
        height: 150,
        fps: 5.0,
        max_seconds: 4.0,
        ..ReplayOptions::default()
    };
    let replay = Replay::new(&model, &track.samples(), &opts).unwrap();
    // 40 s in at most 4 s: ten times faster, a frame every 2 s of the run
    assert!((replay.speedup() - 10.0).abs() < 1e-12);
    assert_eq!(replay.frame_times().len(), 21);
    let dir = tmp("long");
    assert_eq!(replay.write_gif(&dir.join("r.gif")).unwrap(), 21);
    let gif = decode_gif(&dir.join("r.gif"));
    assert_eq!((gif.width, gif.height, gif.frames.len()), (200, 150, 21));
}

/// The samples of one configuration, with a target.
fn still_track(q: &[f64]) -> Vec<ReplaySample> {
    let mut qq = [0.0; MAX_DOF];
    qq[..q.len()].copy_from_slice(q);
    (0..2)
        .map(|i| ReplaySample {
            t: i as f64 * 0.1,
            q: qq,
            target: Some(Vector3::new(1.2, -0.6, 0.4)),
            target_orientation: Some(Rotation3::from_euler_angles(0.0, 1.5, 0.0)),
            e_norm: Some(0.05),
            sigma_min: Some(0.3),
        })
        .collect()
}

#[test]
fn the_joint_markers_sit_on_the_kinematics_joint_frames() {
    let model = Model::preset("kr30-3").unwrap();
    let q = [0.4, -1.1, 0.9, 0.7, 0.8, -0.5];
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &q).unwrap();
    let joints: Vec<Vector3<f64>> = (0..6)
        .map(|i| data.world_from_joint(i).translation.vector)
        .collect();
    let dir = tmp("joints");
    for view in [
        View::Quad,
        View::Perspective,
        View::Front,
        View::Side,
        View::Top,
    ] {
        let replay = Replay::new(
            &model,
            &still_track(&q),
            &ReplayOptions {
                view,
                ..ReplayOptions::default()
            },
        )
        .unwrap();
        let png = dir.join("still.png");
        replay.write_png_at(0.05, &png).unwrap();
        let (w, _, img) = decode_png(&png);
        assert_eq!(
            replay.panels().len(),
            if view == View::Quad { 4 } else { 1 }
        );
        for p in replay.panels() {
            for (i, j) in joints.iter().enumerate() {
                let px = p.project(j);
                assert!(
                    px.0 >= p.x && px.0 < p.x + p.w && px.1 >= p.y && px.1 < p.y + p.h,
                    "{:?}: joint {i} at {px:?} outside its panel",
                    p.view
                );
                assert_eq!(
                    pixel(&img, w, px),
                    rgb!(colors::JOINT),
                    "{:?}: joint {} at {px:?}",
                    p.view,
                    i + 1
                );
            }
            // the orthographic views are true projections: one scale, along the view's axes
            let (h, v) = match p.view {
                View::Front => (0, 2),
                View::Side => (1, 2),
                View::Top => (0, 1),
                _ => continue,
            };
            let (a, b) = (joints[0], joints[5]);
            let (pa, pb) = (p.project_f(&a), p.project_f(&b));
            let sx = (pb.0 - pa.0) / (b[h] - a[h]);
            let sy = -(pb.1 - pa.1) / (b[v] - a[v]);
            assert!(
                sx > 10.0 && (sx - sy).abs() < 1e-9 * sx,
                "{:?}: {sx} {sy}",
                p.view
            );
            for j in &joints {
                let pj = p.project_f(j);
                assert!((pj.0 - pa.0 - sx * (j[h] - a[h])).abs() < 1e-6);
                assert!((pj.1 - pa.1 + sx * (j[v] - a[v])).abs() < 1e-6);
            }
        }
    }
}

#[test]
fn the_same_run_gives_the_same_bytes() {
    let scenario = paper_scenario(1.0);
    let outputs = RunOutputs {
        replay: Some(ReplayOptions {
            width: 320,
            height: 240,
            ..ReplayOptions::default()
        }),
        frames: false,
        still_at: Some(0.5),
    };
    let (a, b) = (tmp("det-a"), tmp("det-b"));
    run_to_dir_with(&scenario, &a, &outputs).unwrap();
    run_to_dir_with(&scenario, &b, &outputs).unwrap();
    for f in ["replay.gif", "replay_t0.5.png", "trace.csv"] {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(x.len() > 1000, "{f}");
        assert!(x == y, "{f} differs between two identical runs");
    }
}

#[test]
fn an_rsi_log_replays_from_its_axis_positions_in_degrees() {
    let dir = tmp("rsi");
    let log = dir.join("rsi.csv");
    let q_deg = [20.0, -60.0, 50.0, 30.0, 40.0, -25.0];
    let mut text = String::from(
        "ipoc,t_s,reply_latency_us,a1,a2,a3,a4,a5,a6,ak1,ak2,ak3,ak4,ak5,ak6,error_m,phase\n",
    );
    // two RSI runs in one log: the second one's clock restarts
    for (k, t) in [0.0, 0.004, 0.008, 0.0, 0.004].iter().enumerate() {
        text.push_str(&format!("{},{t:.3},50.0", 1000 + 4 * k));
        for v in q_deg {
            text.push_str(&format!(",{v:.6}"));
        }
        text.push_str(",0,0,0,0,0,0,");
        text.push_str(if k == 0 {
            ",waiting\n"
        } else {
            "1.000000e-3,tracking\n"
        });
    }
    std::fs::write(&log, text).unwrap();
    let track = ReplayTrack::from_log_file(&log, 6).unwrap();
    let s = track.samples();
    assert_eq!(s.len(), 5);
    for (s, t) in s.iter().zip([0.0, 0.004, 0.008, 0.008, 0.012]) {
        assert!((s.t - t).abs() < 1e-12, "{} vs {t}", s.t);
    }
    assert_eq!(s[0].e_norm, None);
    assert_eq!(s[1].e_norm, Some(1e-3));
    // the CLI: the still's joint markers are on the joint frames of q in radians
    let out = Command::new(bin())
        .args([
            "replay",
            log.to_str().unwrap(),
            "--robot",
            "kr30-3",
            "--at",
            "0.008",
        ])
        .args(["--size", "480x360"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.join("rsi.gif").exists());
    let (w, _, img) = decode_png(&dir.join("rsi_t0.008.png"));
    let model = Model::preset("kr30-3").unwrap();
    let q: Vec<f64> = q_deg.iter().map(|d: &f64| d.to_radians()).collect();
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &q).unwrap();
    let replay = Replay::new(
        &model,
        &s,
        &ReplayOptions {
            width: 480,
            height: 360,
            ..ReplayOptions::default()
        },
    )
    .unwrap();
    for p in replay.panels() {
        for i in 0..6 {
            let px = p.project(&data.world_from_joint(i).translation.vector);
            assert_eq!(
                pixel(&img, w, px),
                rgb!(colors::JOINT),
                "{:?} joint {}",
                p.view,
                i + 1
            );
        }
    }
}

#[test]
fn a_trace_csv_replays_and_bad_logs_are_one_line_errors() {
    let dir = tmp("trace");
    let scenario_file = dir.join("s.toml");
    std::fs::write(
        &scenario_file,
        "[robot]\npreset = \"kr30-3-transport\"\n[target]\nposition = [\"1.3\", \"0.2*t\", \"0.5\"]\n\
         [initial]\noffset = [0.0, 0.0, 0.2]\n[controller]\nperiod = 0.004\n[sim]\nduration = 1.0\n",
    )
    .unwrap();
    let run = dir.join("run");
    let out = Command::new(bin())
        .args([
            "run",
            scenario_file.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
        ])
        .args(["--size", "320x240", "--fps", "10", "--at", "0.5"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(decode_gif(&run.join("replay.gif")).frames.len(), 11);
    assert!(run.join("replay_t0.5.png").exists());
    // the run's trace, replayed
    let gif = dir.join("again.gif");
    let out = Command::new(bin())
        .args(["replay", run.join("trace.csv").to_str().unwrap()])
        .args([
            "--robot",
            "kr30-3-transport",
            "--out",
            gif.to_str().unwrap(),
        ])
        .args(["--size", "320x240", "--fps", "10"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let g = decode_gif(&gif);
    assert_eq!((g.width, g.height, g.frames.len()), (320, 240, 11));
    // --no-replay: none
    let quiet = dir.join("quiet");
    let out = Command::new(bin())
        .args([
            "run",
            scenario_file.to_str().unwrap(),
            "--out",
            quiet.to_str().unwrap(),
        ])
        .arg("--no-replay")
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(quiet.join("trace.csv").exists() && !quiet.join("replay.gif").exists());

    let fails = |args: &[&str], expect: &str| {
        let out = Command::new(bin()).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(expect), "{args:?}: {err}");
    };
    let trace = run.join("trace.csv");
    let trace = trace.to_str().unwrap();
    fails(
        &["replay", trace, "--robot", "kr30-3"],
        "q1..q3 but the robot has 6 joints",
    );
    let junk = dir.join("junk.csv");
    std::fs::write(&junk, "a,b\n1,2\n").unwrap();
    fails(
        &["replay", junk.to_str().unwrap(), "--robot", "kr30-3"],
        "junk.csv:1: not a recorded run",
    );
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "t,e_norm,q1,q2,q3\n0,0,0,0,0\n0.1,0,0,x,0\n").unwrap();
    fails(
        &[
            "replay",
            bad.to_str().unwrap(),
            "--robot",
            "kr30-3-transport",
        ],
        "bad.csv:3: column 'q2': 'x' is not a finite number",
    );
    fails(
        &["replay", trace, "--robot", "kr30-3-transport", "--at", "7"],
        "--at 7: outside the recorded run",
    );
    fails(
        &[
            "run",
            scenario_file.to_str().unwrap(),
            "--out",
            quiet.to_str().unwrap(),
            "--at",
            "3",
        ],
        "--at 3: outside the run",
    );
    fails(
        &[
            "replay",
            trace,
            "--robot",
            "kr30-3-transport",
            "--size",
            "big",
        ],
        "--size 'big'",
    );
}

/// `pursuit replay` of `pursuit live`'s joint commands (JSON lines on stdout): the commanded
/// motion is drawn; a bad line is a one-line error naming it.
#[test]
fn live_command_lines_replay_and_bad_lines_are_named() {
    let dir = std::env::temp_dir().join(format!("pursuit-replay-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("commands.jsonl");
    let mut text = String::new();
    for k in 0..500 {
        let t = k as f64 * 0.004;
        text += &format!(
            "{{\"tick\":{k},\"t\":{t:.6},\"q\":[{:.9},-1.2,1.3],\"qd\":[0,0,0],\"phase\":\"tracking\"}}\n",
            0.3 * t
        );
    }
    std::fs::write(&log, &text).unwrap();
    let gif = dir.join("live.gif");
    let out = crate::cli::pursuit(&[
        "replay",
        log.to_str().unwrap(),
        "--robot",
        "kr30-3-transport",
        "--out",
        gif.to_str().unwrap(),
        "--fps",
        "10",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("500 samples"), "{err}");
    assert!(std::fs::metadata(&gif).unwrap().len() > 1000);
    std::fs::write(&log, text.replace("[0.300000000,-1.2,1.3]", "[0.3,-1.2]")).unwrap();
    let bad = dir.join("bad.jsonl");
    let lines: Vec<&str> = text.lines().collect();
    std::fs::write(
        &bad,
        format!(
            "{}\n{}\n{{\"t\": 1.0, \"q\": [0, 1]}}\n",
            lines[0], lines[1]
        ),
    )
    .unwrap();
    crate::cli::assert_bad_input(
        &[
            "replay",
            bad.to_str().unwrap(),
            "--robot",
            "kr30-3-transport",
        ],
        "bad.jsonl:3: \"q\" has 2 values but the robot has 3 joints",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
