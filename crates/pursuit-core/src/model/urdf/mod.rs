//! URDF → [`Model`]: cut the chain from the base link (default: the root) to the tip, fold
//! fixed, floating, planar and locked joints, and resolve mimic joints onto their masters.

use std::collections::{HashMap, HashSet};

use nalgebra::{Unit, Vector3};
use urdf_rs::JointType;

use super::{
    ChainSlot, ChainSpec, Joint, JointKind, LockedJoint, MimicJoint, Model, ModelError, ModelHeader,
};
use crate::math::{iso_from_xyz_rpy, Iso};

mod locate;

use locate::*;

/// Largest joint origin offset component `[m]`.
const MAX_ORIGIN: f64 = 100.0;

pub(super) fn build(xml: &str, source: &str, spec: &ChainSpec) -> Result<Model, ModelError> {
    let robot = urdf_rs::read_from_string(xml).map_err(|e| {
        // The parser's messages carry no position: find the line ourselves (a numeric
        // attribute that does not parse, or the first tag that breaks the nesting).
        let message = one_line(&e.to_string());
        let (line, message) = match missing_limit_attr(xml)
            .or_else(|| bad_number(xml))
            .or_else(|| bad_nesting(xml))
        {
            Some((line, what)) => (line, format!("{what} ({message})")),
            None => (0, message),
        };
        ModelError::Urdf {
            path: source.to_string(),
            line,
            message,
        }
    })?;
    if let Some((line, what)) = trailing_content(xml) {
        return Err(ModelError::Urdf {
            path: source.to_string(),
            line,
            message: format!("content after </robot>: '{what}'"),
        });
    }
    let structure = |message: String| ModelError::Structure {
        path: source.to_string(),
        message,
    };

    // child link -> index of the joint that moves it
    let mut parent_joint: HashMap<&str, usize> = HashMap::new();
    // An error about joint `j`, at the line of its `<element>`.
    let joint_err = |j: &urdf_rs::Joint, element: &str, message: String| ModelError::InvalidJoint {
        path: source.to_string(),
        line: attr_line(xml, &j.name, element, "link"),
        joint: j.name.clone(),
        message,
    };
    // Names are how scenarios, `tip`/`base` and locks refer to joints and links: each once.
    let named = |tag: &str, name: &str, nth: usize, message: String| ModelError::Urdf {
        path: source.to_string(),
        line: named_line(xml, tag, name, nth),
        message,
    };
    let joint_names = robot.joints.iter().map(|j| ("joint", j.name.as_str()));
    let link_names = robot.links.iter().map(|l| ("link", l.name.as_str()));
    let mut seen: HashSet<(&str, &str)> = HashSet::new();
    for (tag, name) in joint_names.chain(link_names) {
        if name.trim().is_empty() {
            return Err(named(tag, name, 0, format!("a {tag} without a name")));
        }
        if !seen.insert((tag, name)) {
            return Err(named(
                tag,
                name,
                1,
                format!("{tag} name '{name}' is used twice"),
            ));
        }
    }
    for (i, j) in robot.joints.iter().enumerate() {
        if j.parent.link == j.child.link {
            return Err(joint_err(
                j,
                "parent",
                format!(
                    "link '{}' is both its parent and its child (a joint must connect two links)",
                    j.child.link
                ),
            ));
        }
        if parent_joint.insert(j.child.link.as_str(), i).is_some() {
            return Err(joint_err(
                j,
                "child",
                format!("link '{}' is the child of two joints", j.child.link),
            ));
        }
    }
    let link_names: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
    for j in &robot.joints {
        for (element, l) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if !link_names.contains(&l.as_str()) {
                return Err(joint_err(
                    j,
                    element,
                    format!("refers to undefined link '{l}'"),
                ));
            }
        }
    }
    let roots: Vec<&str> = link_names
        .iter()
        .copied()
        .filter(|l| !parent_joint.contains_key(l))
        .collect();
    let root = match roots.as_slice() {
        [r] => *r,
        [] => return Err(structure("no root link (the joints form a cycle)".into())),
        many => {
            return Err(structure(format!(
                "several root links ({}): not a single tree",
                many.join(", ")
            )))
        }
    };

    // Path from a link up to the root, as joint indices (tip first).
    let path_to_root = |link: &str| -> Result<Vec<usize>, ModelError> {
        let mut path = Vec::new();
        let mut cur = link;
        while let Some(&ji) = parent_joint.get(cur) {
            if path.len() > robot.joints.len() {
                return Err(structure("the joints form a cycle".into()));
            }
            path.push(ji);
            cur = robot.joints[ji].parent.link.as_str();
        }
        Ok(path)
    };
    // The chain's base: a given link, or the root.
    let base: &str = match &spec.base {
        Some(b) => {
            if !link_names.contains(&b.as_str()) {
                return Err(ModelError::UnknownLink {
                    path: source.to_string(),
                    link: b.clone(),
                    known: link_names.join(", "),
                });
            }
            b.as_str()
        }
        None => root,
    };
    // Path from a link up to the base, as joint indices (tip first); `None` if the link is
    // not below the base.
    let path_to_base = |link: &str| -> Result<Option<Vec<usize>>, ModelError> {
        let path = path_to_root(link)?;
        if base == root {
            return Ok(Some(path));
        }
        match path
            .iter()
            .position(|&ji| robot.joints[ji].parent.link == base)
        {
            Some(k) => Ok(Some(path[..=k].to_vec())),
            None if link == base => Ok(Some(Vec::new())),
            None => Ok(None),
        }
    };
    let is_locked = |name: &str| spec.locked.iter().any(|l| l.name == name);
    // An independent movable joint (a column of the Jacobian): floating and planar joints
    // count as fixed, mimic joints follow another.
    let independent = |ji: usize| {
        let j = &robot.joints[ji];
        matches!(
            j.joint_type,
            JointType::Revolute | JointType::Continuous | JointType::Prismatic
        ) && j.mimic.is_none()
            && !is_locked(&j.name)
    };

    let (tip, tip_choice): (String, Option<String>) = match &spec.tip {
        Some(t) => {
            if !link_names.contains(&t.as_str()) {
                return Err(ModelError::UnknownLink {
                    path: source.to_string(),
                    link: t.clone(),
                    known: link_names.join(", "),
                });
            }
            (t.clone(), None)
        }
        None => {
            let (t, why) = default_tip(&robot, &link_names, base, &path_to_base, &independent)
                .map_err(structure)??;
            (t, Some(why))
        }
    };

    let Some(mut chain) = path_to_base(&tip)? else {
        return Err(structure(format!(
            "tip '{tip}' is not below the base link '{base}' (pass a tip under it, or another --base)"
        )));
    };
    chain.reverse();
    let on_chain = |name: &str| chain.iter().any(|&ji| robot.joints[ji].name == name);
    // Masters of the chain's mimic joints, which may be locked although off the chain.
    let masters: Vec<&str> = chain
        .iter()
        .filter_map(|&ji| robot.joints[ji].mimic.as_ref().map(|m| m.joint.as_str()))
        .collect();
    for l in &spec.locked {
        if !on_chain(&l.name) && !masters.contains(&l.name.as_str()) {
            return Err(ModelError::UnknownJoint {
                path: source.to_string(),
                joint: l.name.clone(),
                tip: tip.clone(),
            });
        }
    }
    // Independent joints of the chain, by URDF joint index → column.
    let columns: HashMap<usize, usize> = chain
        .iter()
        .copied()
        .filter(|&ji| independent(ji))
        .enumerate()
        .map(|(col, ji)| (ji, col))
        .collect();

    let mut joints: Vec<Joint> = Vec::new();
    let mut mimics: Vec<MimicJoint> = Vec::new();
    let mut order: Vec<ChainSlot> = Vec::new();
    let mut locked: Vec<LockedJoint> = Vec::new();
    let mut acc = Iso::identity(); // pending fixed transform since the last moving joint
    for &ji in &chain {
        let j = &robot.joints[ji];
        // The line of the joint's element, or of `attr` on its `<element>` if given.
        let bad_at = |element: &str, attr: &str, message: String| ModelError::InvalidJoint {
            path: source.to_string(),
            line: attr_line(xml, &j.name, element, attr),
            joint: j.name.clone(),
            message,
        };
        let bad = |message: String| bad_at("", "", message);
        let origin = iso_from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0);
        if origin.translation.vector.iter().any(|v| !v.is_finite())
            || j.origin.rpy.0.iter().any(|v| !v.is_finite())
        {
            return Err(bad_at("origin", "", "origin has a non-finite value".into()));
        }
        let far = j.origin.xyz.0.iter().any(|v| v.abs() > MAX_ORIGIN);
        let turned = j
            .origin
            .rpy
            .0
            .iter()
            .any(|v| v.abs() > super::MAX_ROTATIONAL_LIMIT);
        if far || turned {
            return Err(bad_at(
                "origin",
                if far { "xyz" } else { "rpy" },
                format!(
                    "origin xyz {:?} rpy {:?} outside ±{MAX_ORIGIN} m / ±{:.4} rad",
                    j.origin.xyz.0,
                    j.origin.rpy.0,
                    super::MAX_ROTATIONAL_LIMIT
                ),
            ));
        }
        let kind = match j.joint_type {
            JointType::Fixed | JointType::Floating | JointType::Planar => {
                // Floating and planar joints (a mobile base) are held at their origin.
                if is_locked(&j.name) {
                    return Err(bad(if matches!(j.joint_type, JointType::Fixed) {
                        "is a fixed joint: there is nothing to lock (drop this lock)".to_string()
                    } else {
                        "is a floating or planar joint, held at its origin: there is nothing to \
                         lock (drop this lock)"
                            .to_string()
                    }));
                }
                acc *= origin;
                continue;
            }
            JointType::Revolute => JointKind::Revolute,
            JointType::Continuous => JointKind::Continuous,
            JointType::Prismatic => JointKind::Prismatic,
            ref other => {
                return Err(bad(format!(
                    "type '{}' is not supported on the chain (revolute, continuous, prismatic, \
                     fixed; floating and planar are held at their origin)",
                    format!("{other:?}").to_lowercase()
                )))
            }
        };
        let a = Vector3::from(j.axis.xyz.0);
        // The norm must be finite too: `1e308 1e308 0` overflows to an infinite norm and would
        // normalise to a zero axis.
        let norm = a.norm();
        if a.iter().any(|v| !v.is_finite()) || !norm.is_finite() || norm <= 1e-9 {
            return Err(bad_at(
                "axis",
                "xyz",
                format!("axis {:?} is not a direction", j.axis.xyz.0),
            ));
        }
        let axis = Unit::new_normalize(a);
        if let Some(m) = &j.mimic {
            let bad_mimic = |message: String| bad_at("mimic", "joint", message);
            if is_locked(&j.name) {
                return Err(bad_mimic(format!(
                    "is a mimic joint of '{}': lock '{}' instead (this one follows it)",
                    m.joint, m.joint
                )));
            }
            let mult = m.multiplier.unwrap_or(1.0);
            let offset = m.offset.unwrap_or(0.0);
            if !(mult.is_finite() && offset.is_finite()) {
                return Err(bad_at(
                    "mimic",
                    if mult.is_finite() {
                        "offset"
                    } else {
                        "multiplier"
                    },
                    "<mimic> multiplier and offset must be finite".into(),
                ));
            }
            let Some(mi) = robot.joints.iter().position(|o| o.name == m.joint) else {
                return Err(bad_mimic(format!(
                    "<mimic joint=\"{}\">: no joint of that name",
                    m.joint
                )));
            };
            let master = &robot.joints[mi];
            if let Some(mm) = &master.mimic {
                return Err(bad_mimic(format!(
                    "mimics '{}', itself a mimic joint (of '{}'): a mimic of a mimic is not \
                     supported; point <mimic joint> at '{}' with the product of the multipliers",
                    master.name, mm.joint, mm.joint
                )));
            }
            if let Some(l) = spec.locked.iter().find(|l| l.name == master.name) {
                // The master is held: so is this joint, at m·v + o.
                let value = mult * l.value + offset;
                acc = acc * origin * motion(kind, &axis, value);
                locked.push(LockedJoint {
                    name: j.name.clone(),
                    value,
                });
                continue;
            }
            let Some(&col) = columns.get(&mi) else {
                return Err(bad_mimic(if on_chain(&master.name) {
                    format!(
                        "mimics '{}', which does not move (type {})",
                        master.name,
                        format!("{:?}", master.joint_type).to_lowercase()
                    )
                } else {
                    format!(
                        "mimics '{}', which is not on the chain {base} -> {tip}: lock it \
                         (--lock {}=VALUE, [robot] lock) or choose a tip below it",
                        master.name, master.name
                    )
                }));
            };
            order.push(ChainSlot::Mimic(mimics.len()));
            mimics.push(MimicJoint {
                name: j.name.clone(),
                child_link: j.child.link.clone(),
                kind,
                parent_from_joint: acc * origin,
                axis,
                master: col,
                multiplier: mult,
                offset,
            });
            acc = Iso::identity();
            continue;
        }
        let position_limits = match kind {
            JointKind::Continuous => None,
            _ => {
                let (lo, hi) = (j.limit.lower, j.limit.upper);
                let attr = if lo.is_finite() { "upper" } else { "lower" };
                if lo == 0.0 && hi == 0.0 && kind == JointKind::Revolute {
                    if is_locked(&j.name) {
                        None
                    } else {
                        // URDF < 1.2 defaults missing limits to 0: a revolute joint that
                        // cannot move.
                        return Err(bad_at("limit", "", "revolute joint without <limit lower/upper> (use type continuous, or give limits)".into()));
                    }
                } else {
                    super::check_position_limits(kind, lo, hi)
                        .map_err(|m| bad_at("limit", attr, m))?;
                    Some([lo, hi])
                }
            }
        };
        if let Some(l) = spec.locked.iter().find(|l| l.name == j.name) {
            super::check_lock(l.value, position_limits).map_err(&bad)?;
            acc = acc * origin * motion(kind, &axis, l.value);
            locked.push(l.clone());
            continue;
        }
        // A `velocity` (or `acceleration`) attribute that is given must be a real limit: NaN,
        // 0 or a negative value does not silently mean "no limit".
        let rate = |attr: &str, v: f64, max: f64| -> Result<Option<f64>, ModelError> {
            let given = has_attr(xml, &j.name, "limit", attr);
            if !(given || v.is_finite() && v > 0.0) {
                return Ok(None);
            }
            super::check_rate_limit(&format!("<limit {attr}>"), v, max)
                .map_err(|m| bad_at("limit", attr, m))?;
            Ok(Some(v))
        };
        let max_velocity = rate("velocity", j.limit.velocity, super::MAX_JOINT_SPEED)?;
        // The effort is not used (a kinematic controller), but a negative or non-finite one is
        // a broken file, not a value to pass over.
        let effort = j.limit.effort;
        if has_attr(xml, &j.name, "limit", "effort") && !(effort.is_finite() && effort >= 0.0) {
            return Err(bad_at(
                "limit",
                "effort",
                format!("<limit effort> = {effort} must be non-negative and finite"),
            ));
        }
        // urdf-rs does not read `acceleration` from the attribute: take it from the text.
        let accel = attr_value(xml, &j.name, "limit", "acceleration")
            .map_or(f64::INFINITY, |v| v.trim().parse().unwrap_or(f64::NAN));
        let max_acceleration = rate("acceleration", accel, super::MAX_JOINT_ACCEL)?;
        order.push(ChainSlot::Joint(joints.len()));
        joints.push(Joint {
            name: j.name.clone(),
            child_link: j.child.link.clone(),
            kind,
            parent_from_joint: acc * origin,
            axis,
            position_limits,
            max_velocity,
            max_acceleration,
        });
        acc = Iso::identity();
    }
    // Locked masters off the chain: their value checked against their limits too.
    for l in &spec.locked {
        if on_chain(&l.name) {
            continue;
        }
        let j = robot.joints.iter().find(|j| j.name == l.name);
        if let Some(j) = j {
            let limits = match j.joint_type {
                JointType::Revolute | JointType::Prismatic => Some([j.limit.lower, j.limit.upper]),
                _ => None,
            };
            super::check_lock(l.value, limits).map_err(|message| ModelError::InvalidJoint {
                path: source.to_string(),
                line: attr_line(xml, &j.name, "", ""),
                joint: j.name.clone(),
                message,
            })?;
        }
    }
    if joints.is_empty() || joints.len() > super::MAX_DOF {
        return Err(ModelError::DofCount {
            path: source.to_string(),
            tip,
            n: joints.len(),
            max: super::MAX_DOF,
        });
    }
    let tip_from_tool = spec.tip_from_tool.unwrap_or_else(Iso::identity);
    Model::from_chain(
        ModelHeader {
            name: robot.name.clone(),
            source: source.to_string(),
            base_link: base.to_string(),
            tip_link: tip,
            tip_choice,
        },
        joints,
        mimics,
        order,
        locked,
        acc * tip_from_tool,
        tip_from_tool,
    )
}

/// How a link name ranks as a tool point: 4 `tool0`, 3 `flange`, 2 a TCP, 1 an end-effector
/// link, 0 anything else.
fn tool_name_rank(name: &str) -> u8 {
    let n = name.to_ascii_lowercase();
    if n == "tool0" || n.ends_with("_tool0") {
        4
    } else if n == "flange" || n.ends_with("_flange") {
        3
    } else if n == "tcp" || n.ends_with("_tcp") || n == "tool_center_point" {
        2
    } else if n == "ee_link" || n.ends_with("_ee_link") || n.contains("end_effector") {
        1
    } else {
        0
    }
}

/// A sensor's or a camera's frame, never a default tip.
fn is_sensor_frame(name: &str) -> bool {
    let n = name.to_ascii_lowercase();
    [
        "camera", "optical", "depth", "imu", "sensor", "lidar", "laser",
    ]
    .iter()
    .any(|w| n.contains(w))
}

/// The default tip rule: among the leaf links below `base` and the links named like a tool
/// point, the chains of 1 to [`super::MAX_DOF`] independent joints, ranked by (not a sensor
/// frame, name rank ([`tool_name_rank`]), independent joints); ties go to the first in file
/// order. The outer error: no such chain (the message says why); the inner: a structure
/// error. Returns the tip and a one-line account of the choice.
#[allow(clippy::type_complexity)]
fn default_tip(
    robot: &urdf_rs::Robot,
    link_names: &[&str],
    base: &str,
    path_to_base: &dyn Fn(&str) -> Result<Option<Vec<usize>>, ModelError>,
    independent: &dyn Fn(usize) -> bool,
) -> Result<Result<(String, String), ModelError>, String> {
    let is_parent = |l: &str| robot.joints.iter().any(|j| j.parent.link == l);
    // (key, link, dof)
    let mut ranked: Vec<((bool, u8, usize), &str)> = Vec::new();
    let mut too_deep: Option<(&str, usize)> = None;
    for &l in link_names {
        let rank = tool_name_rank(l);
        if l == base || (is_parent(l) && rank == 0) {
            continue;
        }
        let path = match path_to_base(l) {
            Ok(Some(p)) => p,
            Ok(None) => continue,
            Err(e) => return Ok(Err(e)),
        };
        let dof = path.into_iter().filter(|&j| independent(j)).count();
        if dof == 0 {
            continue;
        }
        if dof > super::MAX_DOF {
            if too_deep.is_none_or(|(_, d)| dof > d) {
                too_deep = Some((l, dof));
            }
            continue;
        }
        ranked.push(((!is_sensor_frame(l), rank, dof), l));
    }
    let Some(best) = ranked.iter().map(|r| r.0).max() else {
        return Err(match too_deep {
            Some((l, n)) => format!(
                "no default tip: every chain from '{base}' has more than {} movable joints \
                 (the chain to '{l}' has {n}); pass --tip, a --base nearer the arm, or lock joints",
                super::MAX_DOF
            ),
            None => format!("no default tip: no link below '{base}' is moved by a joint"),
        });
    };
    let ties: Vec<&str> = ranked.iter().filter(|r| r.0 == best).map(|r| r.1).collect();
    let tip = ties[0];
    let (_, rank, dof) = best;
    let why = match rank {
        4 | 3 => format!("the link named '{tip}'"),
        2 => "a TCP link".to_string(),
        1 => "an end-effector link".to_string(),
        _ => "the deepest leaf link".to_string(),
    };
    let mut account = format!("default: {why}, {dof} movable joints from '{base}'");
    if !best.0 {
        account.push_str("; only sensor frames qualify");
    }
    if ties.len() > 1 {
        let others: Vec<String> = ties[1..].iter().take(4).map(|t| format!("'{t}'")).collect();
        account.push_str(&format!(
            "; ambiguous, first in file order of {} equal candidates (also {}{}): pass --tip",
            ties.len(),
            others.join(", "),
            if ties.len() > 5 { ", ..." } else { "" }
        ));
    }
    Ok(Ok((tip.to_string(), account)))
}

/// The transform a joint applies at value `q`.
pub(crate) fn motion(kind: JointKind, axis: &Unit<Vector3<f64>>, q: f64) -> Iso {
    match kind {
        JointKind::Prismatic => Iso::from_parts(
            (axis.into_inner() * q).into(),
            nalgebra::Rotation3::identity(),
        ),
        _ => Iso::from_parts(
            nalgebra::Translation3::identity(),
            nalgebra::Rotation3::from_axis_angle(axis, q),
        ),
    }
}
