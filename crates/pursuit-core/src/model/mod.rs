//! Robot models: a serial chain of movable joints from a base link to a tool point.
//!
//! A [`Model`] is built once — from a URDF ([`Model::from_urdf_str`]), a DH table
//! ([`Model::from_dh_toml_str`]) or a built-in preset ([`Model::preset`]) — and is never mutated by
//! the algorithms. Fixed joints, locked joints and the tool offset are folded into the constant
//! transforms between movable joints at build time, so the kinematic loops see only movable joints.

mod dh;
mod presets;
mod urdf;

use std::path::Path;

use crate::math::Iso;
use crate::tomlx::num;
use nalgebra::{Unit, Vector3};

pub use presets::{Preset, KR30_3_DH_MODIFIED, KR30_3_DH_STANDARD, KR30_3_URDF, PRESETS};

/// Largest number of movable joints a model may have: every per-joint buffer is a fixed-size
/// array on the stack of this length.
pub const MAX_DOF: usize = 7;

/// Largest number of moving joints on a chain, the independent joints and the mimic joints
/// that follow them ([`MimicJoint`]): the kinematic pass's per-joint buffers have this length.
pub const MAX_CHAIN: usize = 2 * MAX_DOF;

/// Kind of a movable joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about `axis`, with position limits `[rad]`.
    Revolute,
    /// Rotation about `axis` without position limits.
    Continuous,
    /// Translation along `axis` `[m]`.
    Prismatic,
}

impl JointKind {
    /// True for revolute and continuous joints.
    pub fn is_rotational(self) -> bool {
        !matches!(self, JointKind::Prismatic)
    }

    /// Name as in URDF.
    pub fn as_str(self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
        }
    }
}

/// One movable joint of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Joint name (URDF joint name, or the DH row name).
    pub name: String,
    /// Name of the link this joint moves (its child link).
    pub child_link: String,
    /// Kind of motion.
    pub kind: JointKind,
    /// Pose of this joint's frame (at zero joint value) in the frame of the previous movable joint
    /// (after that joint's motion), or in the base frame for the first joint. Fixed and locked
    /// joints in between are folded in.
    pub parent_from_joint: Iso,
    /// Unit joint axis in this joint's frame.
    pub axis: Unit<Vector3<f64>>,
    /// Position limits `[lower, upper]` `[rad]` or `[m]`; `None` for continuous joints.
    pub position_limits: Option<[f64; 2]>,
    /// Maximum speed `[rad/s]` or `[m/s]`, if known.
    pub max_velocity: Option<f64>,
    /// Maximum acceleration `[rad/s²]` or `[m/s²]`, if known (URDF has none).
    pub max_acceleration: Option<f64>,
}

/// A joint of the chain that follows an independent joint (URDF `<mimic>`):
/// `q = multiplier · q_master + offset`, `q̇ = multiplier · q̇_master`. It has no column of its
/// own: its Jacobian column, times the multiplier, is added into the master's.
#[derive(Debug, Clone, PartialEq)]
pub struct MimicJoint {
    /// Joint name.
    pub name: String,
    /// Name of the link this joint moves.
    pub child_link: String,
    /// Kind of motion.
    pub kind: JointKind,
    /// Pose of this joint's frame (at zero joint value) in the frame of the previous moving
    /// joint of the chain (independent or mimic), or in the base frame.
    pub parent_from_joint: Iso,
    /// Unit joint axis in this joint's frame.
    pub axis: Unit<Vector3<f64>>,
    /// Index of the independent joint it follows ([`Model::joints`]).
    pub master: usize,
    /// `multiplier` of `<mimic>` (default 1).
    pub multiplier: f64,
    /// `offset` of `<mimic>` `[rad]` or `[m]` (default 0).
    pub offset: f64,
}

/// One moving joint of the chain, in chain order: an independent joint or a mimic joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChainSlot {
    /// Index into [`Model::joints`].
    Joint(usize),
    /// Index into [`Model::mimic_joints`].
    Mimic(usize),
}

/// A joint held at a fixed value and folded into the chain's constant transforms.
#[derive(Debug, Clone, PartialEq)]
pub struct LockedJoint {
    /// Joint name.
    pub name: String,
    /// The value it is held at `[rad]` or `[m]`.
    pub value: f64,
}

/// How to cut a chain out of a robot description, and what to add to it.
#[derive(Debug, Clone, Default)]
pub struct ChainSpec {
    /// Base link of the chain (URDF): the chain starts at this link's frame and everything
    /// above it is ignored. `None`: the URDF's root link.
    pub base: Option<String>,
    /// Tip link of the chain (URDF). `None`: the default tip rule (see [`Model::from_urdf_str`]).
    pub tip: Option<String>,
    /// Joints to lock, with their values; they become fixed transforms.
    pub locked: Vec<LockedJoint>,
    /// Tool offset: pose of the tool point in the tip link's frame. `None` = identity.
    pub tip_from_tool: Option<Iso>,
}

/// Errors building a model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// File path.
        path: String,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The URDF could not be parsed.
    #[error("{}: malformed URDF: {message}", loc(.path, .line))]
    Urdf {
        /// File path (or `<preset name>`).
        path: String,
        /// 1-based line (0 if unknown).
        line: usize,
        /// Parser message.
        message: String,
    },
    /// The TOML could not be parsed, or a key has a wrong type or value.
    #[error("{path}:{line}: {message}")]
    Toml {
        /// File path.
        path: String,
        /// 1-based line (0 if unknown).
        line: usize,
        /// What is wrong, naming the key.
        message: String,
    },
    /// A link name that the description does not contain.
    #[error("{path}: unknown link '{link}' (links: {known})")]
    UnknownLink {
        /// File path.
        path: String,
        /// The requested link.
        link: String,
        /// Comma-separated known links.
        known: String,
    },
    /// A joint name that is not on the chain.
    #[error("{path}: joint '{joint}' is not on the chain to '{tip}'")]
    UnknownJoint {
        /// File path.
        path: String,
        /// Requested joint.
        joint: String,
        /// The chain's tip link.
        tip: String,
    },
    /// A joint the kinematics cannot represent, or with invalid data.
    #[error("{}: joint '{joint}': {message}", loc(.path, .line))]
    InvalidJoint {
        /// File path.
        path: String,
        /// 1-based line of the joint (or of its offending element/key), 0 if unknown.
        line: usize,
        /// Joint name.
        joint: String,
        /// What is wrong.
        message: String,
    },
    /// The description's link tree is not a tree with one root.
    #[error("{path}: {message}")]
    Structure {
        /// File path.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// Too many or too few movable joints.
    #[error("{path}: the chain to '{tip}' has {n} movable joints; supported: 1 to {max}")]
    DofCount {
        /// File path.
        path: String,
        /// Tip link.
        tip: String,
        /// Movable joints found.
        n: usize,
        /// [`MAX_DOF`].
        max: usize,
    },
    /// An unknown robot name.
    #[error("unknown robot '{name}': not a preset ({known}) nor a .urdf or .toml file")]
    UnknownPreset {
        /// The name given.
        name: String,
        /// Comma-separated preset names.
        known: String,
    },
}

/// `path:line`, or `path` when the line is unknown (0).
fn loc(path: &str, line: &usize) -> String {
    if *line > 0 {
        format!("{path}:{line}")
    } else {
        path.to_string()
    }
}

/// Largest position limit magnitude of a rotational joint `[rad]`, and of angles in model and
/// scenario files: four turns each way (25.1 rad). A larger value is a unit mistake (limits in
/// degrees: 185 rad) or a stand-in for "no limit" (use a continuous joint for that).
pub const MAX_ROTATIONAL_LIMIT: f64 = 8.0 * std::f64::consts::PI;
/// Largest position limit magnitude of a prismatic joint `[m]`.
pub const MAX_PRISMATIC_LIMIT: f64 = 100.0;
/// Largest joint speed a model or scenario may give `[rad/s]` or `[m/s]`: no arm joint comes
/// near it; larger values are unit mistakes or stand-ins for "no limit" (omit the key).
pub const MAX_JOINT_SPEED: f64 = 100.0;
/// Largest joint acceleration a model or scenario may give `[rad/s²]` or `[m/s²]`.
pub const MAX_JOINT_ACCEL: f64 = 1e4;

/// Check a joint's position limits (`kind` decides the bound): finite, lower < upper, within
/// [`MAX_ROTATIONAL_LIMIT`] / [`MAX_PRISMATIC_LIMIT`]. The message names what is wrong.
pub fn check_position_limits(kind: JointKind, lo: f64, hi: f64) -> Result<(), String> {
    let bound = if kind.is_rotational() {
        MAX_ROTATIONAL_LIMIT
    } else {
        MAX_PRISMATIC_LIMIT
    };
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(format!(
            "limits [{}, {}] are not finite (a joint without limits is type continuous)",
            num(lo),
            num(hi)
        ));
    }
    if lo >= hi {
        return Err(format!(
            "limits [{}, {}] are not a range (lower < upper)",
            num(lo),
            num(hi)
        ));
    }
    if lo.abs() > bound || hi.abs() > bound {
        return Err(format!(
            "limits [{}, {}] exceed ±{bound:.4} {}",
            num(lo),
            num(hi),
            if kind.is_rotational() {
                "rad (four turns)"
            } else {
                "m"
            }
        ));
    }
    Ok(())
}

/// Check a speed (`what` = "max speed", ...) or acceleration limit: finite, positive, at most
/// `max`.
pub fn check_rate_limit(what: &str, v: f64, max: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 && v <= max {
        Ok(())
    } else {
        Err(format!(
            "{what} = {}: must be positive, finite and at most {}",
            num(v),
            num(max)
        ))
    }
}

/// Check a locked joint's value against the joint's limits (`None`: unlimited).
pub(crate) fn check_lock(value: f64, limits: Option<[f64; 2]>) -> Result<(), String> {
    if !value.is_finite() {
        return Err(format!("locked at {}: not a finite value", num(value)));
    }
    if let Some([lo, hi]) = limits {
        if value < lo || value > hi {
            return Err(format!(
                "locked at {} outside its limits [{}, {}]",
                num(value),
                num(lo),
                num(hi)
            ));
        }
    }
    Ok(())
}

/// A serial kinematic chain, built once and never mutated by the algorithms.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Robot name.
    pub name: String,
    /// Where the model came from (file path or `preset:NAME`), used in messages.
    pub source: String,
    /// Base (root) link: the frame every pose and Jacobian is expressed in.
    pub base_link: String,
    /// Tip link of the chain.
    pub tip_link: String,
    /// How the tip was chosen when none was given (the default tip rule's one-line account),
    /// `None` when the tip was given or the model has only one.
    pub tip_choice: Option<String>,
    joints: Vec<Joint>,
    /// Mimic joints on the chain.
    mimics: Vec<MimicJoint>,
    /// The chain's moving joints in order.
    order: Vec<ChainSlot>,
    locked: Vec<LockedJoint>,
    /// Pose of the tool point in the last movable joint's frame (fixed joints after it, the
    /// tool offset and any locked joints folded in).
    last_from_tool: Iso,
    /// The tool offset as given (tip link → tool point).
    tip_from_tool: Iso,
    /// Per-joint constants of the kinematic pass, flat in chain order (derived from `joints`).
    hot: Vec<HotJoint>,
}

/// Which local axis a joint moves along; coordinate axes get a cheaper rotation update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum AxisCode {
    X,
    Y,
    Z,
    General,
}

/// What the kinematic pass needs of one joint, precomputed.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct HotJoint {
    pub rot: nalgebra::Matrix3<f64>,
    pub trans: Vector3<f64>,
    pub rot_is_identity: bool,
    pub axis: Unit<Vector3<f64>>,
    pub code: AxisCode,
    /// ±1: the sign of the coordinate axis (`axis = sign·e_code`).
    pub sign: f64,
    pub prismatic: bool,
    /// The independent joint whose value drives this one (its own index, or a mimic's master).
    pub index: usize,
    /// A mimic joint: `q = mult · q[index] + offset`.
    pub mimic: bool,
    pub mult: f64,
    pub offset: f64,
}

impl HotJoint {
    fn of(j: &Joint, index: usize) -> HotJoint {
        HotJoint::new(&j.parent_from_joint, j.axis, j.kind, index)
    }

    fn of_mimic(m: &MimicJoint) -> HotJoint {
        HotJoint {
            mimic: true,
            mult: m.multiplier,
            offset: m.offset,
            ..HotJoint::new(&m.parent_from_joint, m.axis, m.kind, m.master)
        }
    }

    fn new(
        parent_from_joint: &Iso,
        axis: Unit<Vector3<f64>>,
        kind: JointKind,
        index: usize,
    ) -> HotJoint {
        let rot = *parent_from_joint.rotation.matrix();
        let a = axis.into_inner();
        let mut code = AxisCode::General;
        let mut sign = 1.0;
        for (k, c) in [AxisCode::X, AxisCode::Y, AxisCode::Z]
            .into_iter()
            .enumerate()
        {
            let others = (0..3).filter(|&m| m != k).all(|m| a[m] == 0.0);
            if others && a[k].abs() == 1.0 {
                code = c;
                sign = a[k];
            }
        }
        HotJoint {
            rot,
            trans: parent_from_joint.translation.vector,
            rot_is_identity: rot == nalgebra::Matrix3::identity(),
            axis,
            code,
            sign,
            prismatic: kind == JointKind::Prismatic,
            index,
            mimic: false,
            mult: 1.0,
            offset: 0.0,
        }
    }
}

impl Model {
    /// Assemble a model from already folded parts (no mimic joints); checks the joint count.
    pub(crate) fn from_parts(
        header: ModelHeader,
        joints: Vec<Joint>,
        locked: Vec<LockedJoint>,
        last_from_tool: Iso,
        tip_from_tool: Iso,
    ) -> Result<Model, ModelError> {
        let order = (0..joints.len()).map(ChainSlot::Joint).collect();
        Model::from_chain(
            header,
            joints,
            Vec::new(),
            order,
            locked,
            last_from_tool,
            tip_from_tool,
        )
    }

    /// Assemble a model whose chain may hold mimic joints; checks the joint counts.
    pub(crate) fn from_chain(
        header: ModelHeader,
        joints: Vec<Joint>,
        mimics: Vec<MimicJoint>,
        order: Vec<ChainSlot>,
        locked: Vec<LockedJoint>,
        last_from_tool: Iso,
        tip_from_tool: Iso,
    ) -> Result<Model, ModelError> {
        if joints.is_empty() || joints.len() > MAX_DOF {
            return Err(ModelError::DofCount {
                path: header.source,
                tip: header.tip_link,
                n: joints.len(),
                max: MAX_DOF,
            });
        }
        if order.len() > MAX_CHAIN {
            return Err(ModelError::Structure {
                path: header.source,
                message: format!(
                    "the chain to '{}' has {} moving joints with its mimic joints; supported: \
                     at most {MAX_CHAIN}",
                    header.tip_link,
                    order.len()
                ),
            });
        }
        let mut model = Model {
            hot: Vec::new(),
            name: header.name,
            source: header.source,
            base_link: header.base_link,
            tip_link: header.tip_link,
            tip_choice: header.tip_choice,
            joints,
            mimics,
            order,
            locked,
            last_from_tool,
            tip_from_tool,
        };
        model.rebuild_hot();
        Ok(model)
    }

    fn rebuild_hot(&mut self) {
        self.hot = self
            .order
            .iter()
            .map(|s| match *s {
                ChainSlot::Joint(i) => HotJoint::of(&self.joints[i], i),
                ChainSlot::Mimic(k) => HotJoint::of_mimic(&self.mimics[k]),
            })
            .collect();
    }

    /// Load a robot by argument as the CLI takes it: a preset name, a `.urdf` file or a `.toml`
    /// DH table.
    pub fn load(arg: &str, spec: &ChainSpec) -> Result<Model, ModelError> {
        for (k, l) in spec.locked.iter().enumerate() {
            if spec.locked[..k].iter().any(|o| o.name == l.name) {
                return Err(ModelError::InvalidJoint {
                    path: arg.to_string(),
                    line: 0,
                    joint: l.name.clone(),
                    message: "locked twice: give each joint one lock value".into(),
                });
            }
        }
        if let Some(model) = presets::lookup(arg, spec)? {
            return Ok(model);
        }
        let lower = arg.to_ascii_lowercase();
        if lower.ends_with(".xacro") {
            return Err(ModelError::Structure {
                path: arg.to_string(),
                message: "a xacro file: expand it to URDF first (`xacro FILE.urdf.xacro > \
                          robot.urdf`, or `ros2 run xacro xacro ...`), then load robot.urdf"
                    .into(),
            });
        }
        if lower.ends_with(".urdf") || lower.ends_with(".xml") {
            Model::from_urdf_file(arg, spec)
        } else if lower.ends_with(".toml") {
            Model::from_dh_toml_file(arg, spec)
        } else {
            Err(ModelError::UnknownPreset {
                name: arg.to_string(),
                known: PRESETS
                    .iter()
                    .map(|p| p.name)
                    .collect::<Vec<_>>()
                    .join(", "),
            })
        }
    }

    /// A built-in robot: `kr30-3` or `kr30-3-transport` (see [`PRESETS`]).
    pub fn preset(name: &str) -> Result<Model, ModelError> {
        Model::preset_with(name, &ChainSpec::default())
    }

    /// A built-in robot with chain options (tool offset, extra locked joints, other tip).
    pub fn preset_with(name: &str, spec: &ChainSpec) -> Result<Model, ModelError> {
        presets::lookup(name, spec)?.ok_or_else(|| ModelError::UnknownPreset {
            name: name.to_string(),
            known: PRESETS
                .iter()
                .map(|p| p.name)
                .collect::<Vec<_>>()
                .join(", "),
        })
    }

    /// Read a URDF file; see [`Model::from_urdf_str`].
    pub fn from_urdf_file(path: impl AsRef<Path>, spec: &ChainSpec) -> Result<Model, ModelError> {
        let path = path.as_ref();
        let text = read(path)?;
        Model::from_urdf_str(&text, &path.display().to_string(), spec)
    }

    /// Build the chain from the URDF's root link to `spec.tip`.
    ///
    /// Revolute, continuous, prismatic and fixed joints are supported; position and velocity
    /// limits are read from `<limit>`. Without a tip, the leaf with the most movable joints on
    /// its path is taken (ties: a leaf named `tool0`, else the first in file order).
    /// `source` names the file in error messages.
    pub fn from_urdf_str(xml: &str, source: &str, spec: &ChainSpec) -> Result<Model, ModelError> {
        urdf::build(xml, source, spec)
    }

    /// Read a DH table TOML file; see [`Model::from_dh_toml_str`].
    pub fn from_dh_toml_file(
        path: impl AsRef<Path>,
        spec: &ChainSpec,
    ) -> Result<Model, ModelError> {
        let path = path.as_ref();
        let text = read(path)?;
        Model::from_dh_toml_str(&text, &path.display().to_string(), spec)
    }

    /// Build a chain from a DH table (standard or modified convention) in TOML; the format is in
    /// `docs/robots.md`.
    pub fn from_dh_toml_str(
        text: &str,
        source: &str,
        spec: &ChainSpec,
    ) -> Result<Model, ModelError> {
        dh::build(text, source, spec)
    }

    /// Number of movable joints `n` (columns of the Jacobian).
    pub fn nq(&self) -> usize {
        self.joints.len()
    }

    pub(crate) fn hot(&self) -> &[HotJoint] {
        &self.hot
    }

    /// The movable joints, in chain order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Mimic joints on the chain (they follow independent joints and add no column).
    pub fn mimic_joints(&self) -> &[MimicJoint] {
        &self.mimics
    }

    /// The chain's moving joints (independent and mimic) in order.
    pub fn chain(&self) -> &[ChainSlot] {
        &self.order
    }

    /// Joints locked at fixed values (folded into the chain).
    pub fn locked_joints(&self) -> &[LockedJoint] {
        &self.locked
    }

    /// Pose of the tool point in the last movable joint's frame.
    pub fn last_from_tool(&self) -> &Iso {
        &self.last_from_tool
    }

    /// The tool offset (tip link → tool point).
    pub fn tip_from_tool(&self) -> &Iso {
        &self.tip_from_tool
    }

    /// Index of a movable joint by name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// A copy with other limits (scenario overrides). Only the model builder and the scenario
    /// loader call this; algorithms never mutate a model.
    pub fn with_joint_limits(mut self, mut f: impl FnMut(usize, &mut Joint)) -> Model {
        for (i, j) in self.joints.iter_mut().enumerate() {
            f(i, j);
        }
        self.rebuild_hot();
        self
    }

    /// The midpoint of each joint's range (0 for continuous joints), a neutral start for IK.
    pub fn neutral_configuration(&self) -> Vec<f64> {
        self.joints
            .iter()
            .map(|j| j.position_limits.map_or(0.0, |[lo, hi]| 0.5 * (lo + hi)))
            .collect()
    }

    /// An upper bound of the distance from the first joint's origin to the tool point `[m]`:
    /// the sum of the constant offsets along the chain, plus prismatic travel.
    pub fn reach_bound(&self) -> f64 {
        let mut r = 0.0;
        for (k, s) in self.order.iter().enumerate() {
            let (origin, travel) = match *s {
                ChainSlot::Joint(i) => {
                    let j = &self.joints[i];
                    let travel = match (j.kind, j.position_limits) {
                        (JointKind::Prismatic, Some([lo, hi])) => lo.abs().max(hi.abs()),
                        _ => 0.0,
                    };
                    (&j.parent_from_joint, travel)
                }
                ChainSlot::Mimic(m) => {
                    let m = &self.mimics[m];
                    let travel = match (m.kind, self.joints[m.master].position_limits) {
                        (JointKind::Prismatic, Some([lo, hi])) => (m.multiplier * lo + m.offset)
                            .abs()
                            .max((m.multiplier * hi + m.offset).abs()),
                        (JointKind::Prismatic, None) => MAX_PRISMATIC_LIMIT,
                        _ => 0.0,
                    };
                    (&m.parent_from_joint, travel)
                }
            };
            if k > 0 {
                r += origin.translation.vector.norm();
            }
            r += travel;
        }
        r + self.last_from_tool.translation.vector.norm()
    }
}

/// Names shared by every builder.
pub(crate) struct ModelHeader {
    pub name: String,
    pub source: String,
    pub base_link: String,
    pub tip_link: String,
    pub tip_choice: Option<String>,
}

fn read(path: &Path) -> Result<String, ModelError> {
    std::fs::read_to_string(path).map_err(|source| ModelError::Io {
        path: path.display().to_string(),
        source,
    })
}
