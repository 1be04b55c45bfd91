//! `pursuit replay LOG --robot ROBOT`: the replay of a recorded run (a `pursuit run` trace.csv
//! or a `pursuit rsi --log` CSV), drawn as `pursuit run` draws its own; and the replay options
//! `pursuit run` shares.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use pursuit_sim::replay::{Replay, ReplayOptions, ReplayTrack, View};

/// Which view a replay shows.
#[derive(Clone, Copy, ValueEnum)]
pub enum ViewArg {
    /// Perspective plus the front, side and top views, 2 × 2.
    Quad,
    /// Perspective only.
    Perspective,
    /// Front (x right, z up) only.
    Front,
    /// Side (y right, z up) only.
    Side,
    /// Top (x right, y up) only.
    Top,
}

/// How a replay is drawn (shared by `run` and `replay`).
#[derive(Args, Clone)]
pub struct DrawArgs {
    /// Replay view: quad (perspective + front, side, top), perspective, front, side or top.
    #[arg(long, value_enum, default_value = "quad")]
    pub view: ViewArg,
    /// Replay image size, width x height [px].
    #[arg(long, default_value = "640x480", value_name = "WxH")]
    pub size: String,
    /// Replay frames per second.
    #[arg(long, default_value_t = 25.0)]
    pub fps: f64,
    /// Longest replay [s]: a longer run is sped up to fit.
    #[arg(long, default_value_t = 15.0, value_name = "S")]
    pub max_seconds: f64,
    /// Also write every frame of the replay as PNG (replay_frames/frame_NNNN.png).
    #[arg(long)]
    pub frames: bool,
    /// Also write the frame at time T as PNG (replay_t<T>.png) [s].
    #[arg(long, value_name = "T")]
    pub at: Option<f64>,
}

impl DrawArgs {
    /// The replay options these arguments give.
    pub fn options(&self, title: &str) -> Result<ReplayOptions> {
        let (w, h) = self
            .size
            .split_once(['x', 'X'])
            .and_then(|(w, h)| Some((w.trim().parse().ok()?, h.trim().parse().ok()?)))
            .with_context(|| {
                format!(
                    "--size '{}': expected WIDTHxHEIGHT, e.g. 640x480",
                    self.size
                )
            })?;
        if let Some(t) = self.at {
            if !t.is_finite() {
                bail!("--at {t}: not a finite time");
            }
        }
        Ok(ReplayOptions {
            width: w,
            height: h,
            view: match self.view {
                ViewArg::Quad => View::Quad,
                ViewArg::Perspective => View::Perspective,
                ViewArg::Front => View::Front,
                ViewArg::Side => View::Side,
                ViewArg::Top => View::Top,
            },
            fps: self.fps,
            max_seconds: self.max_seconds,
            title: title.to_string(),
        })
    }
}

#[derive(Args)]
pub struct ReplayArgs {
    /// A recorded run: the trace.csv of `pursuit run`, or a `pursuit rsi --log` CSV.
    log: PathBuf,
    /// The robot of the run: a preset, a URDF file (with --tip) or a DH table.
    #[arg(long)]
    robot: String,
    /// Base link of the chain (URDF) [default: the root link].
    #[arg(long, value_name = "LINK")]
    base: Option<String>,
    /// Tip link of the chain (URDF).
    #[arg(long)]
    tip: Option<String>,
    /// Tool offset from the tip link: x,y,z[,roll,pitch,yaw] (m, rad).
    #[arg(long, value_name = "X,Y,Z[,R,P,Y]")]
    tool: Option<String>,
    /// Lock a joint at a value (rad or m): NAME=VALUE; repeatable.
    #[arg(long = "lock", value_name = "NAME=VALUE")]
    lock: Vec<String>,
    /// The GIF to write (default: LOG with the extension .gif).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Title in the header (default: the file's name).
    #[arg(long)]
    title: Option<String>,
    #[command(flatten)]
    draw: DrawArgs,
}

pub fn run(a: ReplayArgs) -> Result<ExitCode> {
    let model = super::RobotArgs {
        robot: a.robot.clone(),
        base: a.base.clone(),
        tip: a.tip.clone(),
        tool: a.tool.clone(),
        lock: a.lock.clone(),
    }
    .load()
    .with_context(|| format!("--robot {}", a.robot))?;
    let title = a.title.clone().unwrap_or_else(|| {
        a.log
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned())
    });
    let opts = a.draw.options(&title)?;
    let t0 = Instant::now();
    let track = ReplayTrack::from_log_file(&a.log, model.nq())?;
    let replay = Replay::new(&model, &track.samples(), &opts)?;
    if let Some(t) = a.draw.at {
        let (t0, t1) = replay.time_range();
        if !(t0 - 1e-9..=t1 + 1e-9).contains(&t) {
            bail!("--at {t}: outside the recorded run ({t0} to {t1} s)");
        }
    }
    let gif = a.out.clone().unwrap_or_else(|| a.log.with_extension("gif"));
    let written = replay.write(&gif, a.draw.frames, a.draw.at)?;
    eprintln!(
        "{}: {} samples, {} frames{} in {:.2} s; wrote {}",
        a.log.display(),
        replay.samples().len(),
        written.frames,
        if replay.speedup() > 1.0 {
            format!(" (x{:.1} speed)", replay.speedup())
        } else {
            String::new()
        },
        t0.elapsed().as_secs_f64(),
        files(&written.files)
    );
    Ok(ExitCode::SUCCESS)
}

/// The files a replay wrote, for the closing line.
pub fn files(files: &[PathBuf]) -> String {
    files
        .iter()
        .map(|f| f.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}
