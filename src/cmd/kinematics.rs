//! `pursuit kinematics`: tool pose, J and J̇ at (q, q̇).

use std::process::ExitCode;

use anyhow::Result;
use clap::Args;
use pursuit_core::{kinematics, Data};

use super::{parse_joint_values, RobotArgs};

#[derive(Args)]
pub struct KinematicsArgs {
    #[command(flatten)]
    robot: RobotArgs,
    /// Joint positions, comma-separated, chain order (rad; m for prismatic joints).
    #[arg(long, allow_hyphen_values = true)]
    q: String,
    /// Joint velocities, comma-separated (rad/s; m/s). Default: zeros.
    #[arg(long, allow_hyphen_values = true)]
    qd: Option<String>,
    /// Print JSON {"pose", "jacobian", "jacobian_dot"} (matrices as lists of rows).
    #[arg(long)]
    json: bool,
}

fn rows(m: impl Fn(usize, usize) -> f64, nr: usize, nc: usize) -> Vec<Vec<f64>> {
    (0..nr)
        .map(|r| (0..nc).map(|c| m(r, c)).collect())
        .collect()
}

/// The report of `pursuit kinematics --json` (matrices as lists of rows; through
/// `serde_json::Value`: keys sorted).
#[derive(serde::Serialize)]
struct KinematicsReport {
    pose: Vec<Vec<f64>>,
    jacobian: Vec<Vec<f64>>,
    jacobian_dot: Vec<Vec<f64>>,
}

pub fn run(a: KinematicsArgs) -> Result<ExitCode> {
    let model = a.robot.load()?;
    let q = parse_joint_values(&a.q, "--q", &model)?;
    let qd = match &a.qd {
        Some(t) => parse_joint_values(t, "--qd", &model)?,
        None => vec![0.0; model.nq()],
    };
    let mut data = Data::new(&model);
    kinematics(&model, &mut data, &q, &qd)?;
    let n = model.nq();
    let pose = data.world_from_tool().to_homogeneous();
    let pose = rows(|r, c| pose[(r, c)], 4, 4);
    let j = rows(|r, c| data.jacobian()[(r, c)], 6, n);
    let jd = rows(|r, c| data.jacobian_dot()[(r, c)], 6, n);
    if a.json {
        println!(
            "{}",
            serde_json::to_value(KinematicsReport {
                pose,
                jacobian: j,
                jacobian_dot: jd,
            })?
        );
    } else {
        let print = |title: &str, m: &[Vec<f64>]| {
            println!("{title}");
            for r in m {
                println!(
                    "  {}",
                    r.iter()
                        .map(|v| format!("{v:>11.6}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                );
            }
        };
        print(
            &format!("pose (base_from_tool, {} -> tool point)", model.base_link),
            &pose,
        );
        print("jacobian (rows vx vy vz wx wy wz, base axes)", &j);
        print("jacobian_dot", &jd);
    }
    Ok(ExitCode::SUCCESS)
}
