//! Built-in robots.

use super::{ChainSpec, LockedJoint, Model, ModelError};

/// A built-in robot model.
#[derive(Debug, Clone, Copy)]
pub struct Preset {
    /// Name used on the command line and in scenarios.
    pub name: &'static str,
    /// One-line description.
    pub description: &'static str,
}

/// The built-in robots.
pub const PRESETS: &[Preset] = &[
    Preset {
        name: "kr30-3",
        description: "KUKA KR 30-3, six axes A1..A6, tool point = tool0 (flange, z out of the flange); acceleration limits assumed (full speed in 0.4 s)",
    },
    Preset {
        name: "kr30-3-transport",
        description: "KUKA KR 30-3 transport axes A1..A3, wrist locked at A4=A5=A6=0, tool point = flange centre (the paper's robot)",
    },
];

/// The KR 30-3 as a URDF-style chain (see `robots/kr30-3.urdf`).
pub const KR30_3_URDF: &str = include_str!("../../robots/kr30-3.urdf");
/// The KR 30-3 as a standard DH table.
pub const KR30_3_DH_STANDARD: &str = include_str!("../../robots/kr30-3-dh-standard.toml");
/// The KR 30-3 as a modified (Craig) DH table.
pub const KR30_3_DH_MODIFIED: &str = include_str!("../../robots/kr30-3-dh-modified.toml");

pub(super) fn lookup(name: &str, spec: &ChainSpec) -> Result<Option<Model>, ModelError> {
    let source = format!("preset:{name}");
    match name {
        "kr30-3" => {
            let mut spec = spec.clone();
            spec.tip.get_or_insert_with(|| "tool0".into());
            Model::from_urdf_str(KR30_3_URDF, &source, &spec).map(Some)
        }
        "kr30-3-transport" => {
            let mut spec = spec.clone();
            spec.tip.get_or_insert_with(|| "flange".into());
            for wrist in ["a4", "a5", "a6"] {
                if !spec.locked.iter().any(|l| l.name == wrist) {
                    spec.locked.push(LockedJoint {
                        name: wrist.into(),
                        value: 0.0,
                    });
                }
            }
            let mut m = Model::from_urdf_str(KR30_3_URDF, &source, &spec)?;
            m.name = "kuka_kr30_3_transport".into();
            // The paper's robot: the paper models no acceleration limits, and its study counts
            // the program's excursions beyond the data-sheet speeds only; the accelerations of
            // kr30-3.urdf (assumed, not published) stay with the kr30-3 preset.
            Ok(Some(m.with_joint_limits(|_, j| j.max_acceleration = None)))
        }
        _ => Ok(None),
    }
}
