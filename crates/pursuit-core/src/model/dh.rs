//! DH table (TOML) → [`Model`], standard and modified (Craig) conventions.
//!
//! Standard: `ᵢ₋₁Tᵢ = Rz(θᵢ)·Tz(dᵢ)·Tx(aᵢ)·Rx(αᵢ)`; modified: `ᵢ₋₁Tᵢ = Rx(αᵢ₋₁)·Tx(aᵢ₋₁)·Rz(θᵢ)·Tz(dᵢ)`
//! (row i holds αᵢ₋₁ and aᵢ₋₁). The joint variable enters as `θ = sign·q + theta` (revolute) or
//! `d = sign·q + d` (prismatic).

use nalgebra::{Rotation3, Translation3, Unit, Vector3};
use serde::Deserialize;

use super::{ChainSpec, Joint, JointKind, LockedJoint, Model, ModelError, ModelHeader};
use crate::math::{iso_from_xyz_rpy, Iso};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DhFile {
    name: Option<String>,
    convention: Convention,
    #[serde(default)]
    angle_unit: AngleUnit,
    #[serde(default)]
    length_unit: LengthUnit,
    #[serde(rename = "joint")]
    joints: Vec<DhRow>,
    tool: Option<ToolOffset>,
}

use crate::tomlx::Exact;

#[derive(Deserialize, Clone, Copy, PartialEq)]
#[serde(rename_all = "lowercase")]
enum Convention {
    Standard,
    Modified,
}

#[derive(Deserialize, Default, Clone, Copy)]
#[serde(rename_all = "lowercase")]
enum AngleUnit {
    #[default]
    Rad,
    Deg,
}

#[derive(Deserialize, Default, Clone, Copy)]
#[serde(rename_all = "lowercase")]
enum LengthUnit {
    #[default]
    M,
    Mm,
}

#[derive(Deserialize, Default, Clone, Copy, PartialEq)]
#[serde(rename_all = "lowercase")]
enum RowKind {
    #[default]
    Revolute,
    Continuous,
    Prismatic,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DhRow {
    name: String,
    #[serde(default, rename = "type")]
    kind: RowKind,
    #[serde(default)]
    theta: f64,
    #[serde(default)]
    d: f64,
    #[serde(default)]
    a: f64,
    #[serde(default)]
    alpha: f64,
    #[serde(default = "one")]
    sign: f64,
    limits: Option<Exact<f64, 2>>,
    max_speed: Option<f64>,
    max_accel: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ToolOffset {
    #[serde(default)]
    xyz: Exact<f64, 3>,
    #[serde(default)]
    rpy: Exact<f64, 3>,
}

/// Largest DH length (`d`, `a`) and tool offset component `[m]`.
const MAX_LENGTH: f64 = 100.0;

fn one() -> f64 {
    1.0
}

pub(super) fn build(text: &str, source: &str, spec: &ChainSpec) -> Result<Model, ModelError> {
    if let Some(b) = spec.base.as_deref().filter(|b| *b != "frame_0") {
        return Err(ModelError::Structure {
            path: source.to_string(),
            message: format!(
                "base link '{b}': a DH table's chain always starts at frame_0 (base links are \
                 chosen in URDF files)"
            ),
        });
    }
    let file: DhFile = toml::from_str(text).map_err(|e| {
        let (line, message) = crate::toml_error_context(text, &e);
        ModelError::Toml {
            path: source.to_string(),
            line,
            message,
        }
    })?;
    // No key takes inf or NaN.
    let index = crate::tomlx::TomlIndex::parse(text).unwrap_or_default();
    if let Some((line, path, raw)) = index.first_non_finite(text) {
        return Err(ModelError::Toml {
            path: source.to_string(),
            line,
            message: format!("{path}: {raw} is not a finite number"),
        });
    }
    let ang = match file.angle_unit {
        AngleUnit::Rad => 1.0,
        AngleUnit::Deg => std::f64::consts::PI / 180.0,
    };
    let len = match file.length_unit {
        LengthUnit::M => 1.0,
        LengthUnit::Mm => 1e-3,
    };
    let mut joints = Vec::new();
    let mut locked = Vec::new();
    let mut tail = Iso::identity(); // constant transform after the previous joint's motion
    for (r, row) in file.joints.iter().enumerate() {
        // The line of the row's `key` (or of its name).
        let bad_key = |key: &str, message: String| {
            let mut line = index.line(text, &format!("joint[{r}].{key}"));
            if line == 0 {
                line = index.line(text, &format!("joint[{r}].name"));
            }
            ModelError::InvalidJoint {
                path: source.to_string(),
                line,
                joint: row.name.clone(),
                message,
            }
        };
        let bad = |message: String| bad_key("name", message);
        // Scenarios and locks refer to joints by name: each given, and once.
        if row.name.trim().is_empty() {
            return Err(bad("a joint needs a name".into()));
        }
        if file.joints[..r].iter().any(|o| o.name == row.name) {
            return Err(bad(format!("joint name '{}' is used twice", row.name)));
        }
        let values = [row.theta, row.d, row.a, row.alpha, row.sign];
        if values.iter().any(|v| !v.is_finite()) {
            return Err(bad("a DH parameter is not finite".into()));
        }
        if row.sign != 1.0 && row.sign != -1.0 {
            return Err(bad_key(
                "sign",
                format!("sign must be 1 or -1, got {}", crate::tomlx::num(row.sign)),
            ));
        }
        let (theta, d, a, alpha) = (row.theta * ang, row.d * len, row.a * len, row.alpha * ang);
        for (key, v, max) in [
            ("theta", theta, super::MAX_ROTATIONAL_LIMIT),
            ("alpha", alpha, super::MAX_ROTATIONAL_LIMIT),
            ("d", d, MAX_LENGTH),
            ("a", a, MAX_LENGTH),
        ] {
            if v.abs() > max {
                return Err(bad_key(
                    key,
                    format!("{key} = {v} exceeds ±{max:.4} (rad or m)"),
                ));
            }
        }
        let kind = match row.kind {
            RowKind::Revolute => JointKind::Revolute,
            RowKind::Continuous => JointKind::Continuous,
            RowKind::Prismatic => JointKind::Prismatic,
        };
        let unit = if kind == JointKind::Prismatic {
            len
        } else {
            ang
        };
        let rz = Iso::from_parts(
            Translation3::identity(),
            Rotation3::from_axis_angle(&Vector3::z_axis(), theta),
        );
        let tz = Iso::from_parts(Translation3::new(0.0, 0.0, d), Rotation3::identity());
        let txrx = Iso::from_parts(
            Translation3::new(a, 0.0, 0.0),
            Rotation3::from_axis_angle(&Vector3::x_axis(), alpha),
        );
        // origin: constant part before the joint motion; after: constant part following it.
        let (origin, after) = match (file.convention, kind) {
            (Convention::Standard, JointKind::Prismatic) => (tail * rz * tz, txrx),
            (Convention::Standard, _) => (tail * rz, tz * txrx),
            (Convention::Modified, JointKind::Prismatic) => {
                (tail * txrx * rz * tz, Iso::identity())
            }
            (Convention::Modified, _) => (tail * txrx * rz, tz),
        };
        let axis = Unit::new_unchecked(Vector3::new(0.0, 0.0, row.sign));
        let position_limits = match (kind, row.limits) {
            (JointKind::Continuous, _) | (_, None) => None,
            (_, Some(Exact([lo, hi]))) => {
                let (lo, hi) = (lo * unit, hi * unit);
                super::check_position_limits(kind, lo, hi).map_err(|m| bad_key("limits", m))?;
                Some([lo, hi])
            }
        };
        if let Some(l) = spec.locked.iter().find(|l| l.name == row.name) {
            super::check_lock(l.value, position_limits).map_err(&bad)?;
            tail = origin * super::urdf::motion(kind, &axis, l.value) * after;
            locked.push(LockedJoint {
                name: l.name.clone(),
                value: l.value,
            });
            continue;
        }
        let positive = |v: Option<f64>, key: &str| -> Result<Option<f64>, ModelError> {
            let max = if key == "max_speed" {
                super::MAX_JOINT_SPEED
            } else {
                super::MAX_JOINT_ACCEL
            };
            match v {
                Some(given) => {
                    let s = given * unit;
                    super::check_rate_limit(key, s, max).map_err(|m| {
                        if unit == 1.0 {
                            return bad_key(key, m);
                        }
                        // in the file's units, as the user wrote it
                        let (u, si) = match kind {
                            JointKind::Prismatic => ("mm", "m"),
                            _ => ("deg", "rad"),
                        };
                        let per = if key == "max_speed" { "/s" } else { "/s²" };
                        bad_key(
                            key,
                            format!(
                                "{key} = {} {u}{per}: must be positive, finite and at most \
                                 {:.1} {u}{per} ({} {si}{per})",
                                crate::tomlx::num(given),
                                max / unit,
                                crate::tomlx::num(max)
                            ),
                        )
                    })?;
                    Ok(Some(s))
                }
                None => Ok(None),
            }
        };
        joints.push(Joint {
            name: row.name.clone(),
            child_link: format!("frame_{}", joints.len() + locked.len() + 1),
            kind,
            parent_from_joint: origin,
            axis,
            position_limits,
            max_velocity: positive(row.max_speed, "max_speed")?,
            max_acceleration: positive(row.max_accel, "max_accel")?,
        });
        tail = after;
    }
    for l in &spec.locked {
        if !file.joints.iter().any(|r| r.name == l.name) {
            return Err(ModelError::UnknownJoint {
                path: source.to_string(),
                joint: l.name.clone(),
                tip: "the last DH frame".into(),
            });
        }
    }
    if let Some(t) = &file.tool {
        let xyz = t.xyz.0.map(|v| v * len);
        let rpy = t.rpy.0.map(|v| v * ang);
        let far = xyz.iter().any(|v| v.abs() > MAX_LENGTH);
        let turned = rpy.iter().any(|v| v.abs() > super::MAX_ROTATIONAL_LIMIT);
        if far || turned {
            let key = if far { "tool.xyz" } else { "tool.rpy" };
            return Err(ModelError::Toml {
                path: source.to_string(),
                line: index.line(text, key),
                message: if far {
                    format!("[tool] xyz: {xyz:?} outside ±{MAX_LENGTH} m")
                } else {
                    format!(
                        "[tool] rpy: {rpy:?} outside ±{:.4} rad",
                        super::MAX_ROTATIONAL_LIMIT
                    )
                },
            });
        }
    }
    let tool = file.tool.as_ref().map_or_else(Iso::identity, |t| {
        iso_from_xyz_rpy(t.xyz.0.map(|v| v * len), t.rpy.0.map(|v| v * ang))
    });
    let tip_from_tool = spec.tip_from_tool.unwrap_or_else(Iso::identity);
    let tip_link = format!("frame_{}", file.joints.len());
    Model::from_parts(
        ModelHeader {
            name: file.name.unwrap_or_else(|| "dh-robot".into()),
            source: source.to_string(),
            base_link: "frame_0".into(),
            tip_link,
            tip_choice: None,
        },
        joints,
        locked,
        tail * tool * tip_from_tool,
        tip_from_tool,
    )
}
