//! Forward kinematics, the geometric Jacobian of the tool point and its time derivative, in one
//! allocation-free recursive pass over a preallocated [`Data`] workspace.
//!
//! Frames and conventions (Pinocchio's `LOCAL_WORLD_ALIGNED`): the Jacobian `J` is 6×n, rows 0–2
//! the linear velocity of the tool point `[m/s]`, rows 3–5 the angular velocity `[rad/s]`, both in
//! base-frame axes; column i belongs to joint i in chain order. `J̇ = dJ/dt` along `q̇`.
//!
//! Equations, for joint i with world axis `zᵢ`, origin `oᵢ`, tool point `pₑ`, angular velocity
//! `ωᵢ₋₁` of the body carrying the joint and `ȯᵢ` the velocity of the joint origin:
//! - revolute: `Jᵢ = [zᵢ × (pₑ − oᵢ); zᵢ]`, `J̇ᵢ = [żᵢ × (pₑ − oᵢ) + zᵢ × (ṗₑ − ȯᵢ); żᵢ]`;
//! - prismatic: `Jᵢ = [zᵢ; 0]`, `J̇ᵢ = [żᵢ; 0]`;
//!
//! with `żᵢ = ωᵢ₋₁ × zᵢ` — exact derivatives, no numerical differentiation.
//!
//! A mimic joint `k` driven by independent joint `i` (`q_k = m·q_i + o`) moves with
//! `q̇_k = m·q̇_i`; its column, times `m`, is added into column `i` (and so is its `J̇` column:
//! `m` is constant).

use nalgebra::{
    Dyn, Matrix3, Matrix6xX, MatrixView, Rotation3, SMatrix, Translation3, Unit, Vector3, Vector6,
    U6,
};

use crate::math::Iso;
use crate::model::{AxisCode, Model, MAX_CHAIN, MAX_DOF};

/// A 6 × [`MAX_DOF`] matrix whose first `n` columns are used.
pub type JacobianBuf = SMatrix<f64, 6, MAX_DOF>;

/// Errors of the kinematic algorithms (cheap to copy; no allocation).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum KinematicsError {
    /// A joint vector of the wrong length.
    #[error("expected {expected} joint values, got {got}")]
    Dimension {
        /// The model's number of joints.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A joint value is NaN or infinite.
    #[error("joint value {index} is not finite")]
    NonFinite {
        /// Index of the value (chain order).
        index: usize,
    },
}

/// Workspace of the kinematic algorithms, sized for one [`Model`]: every buffer lives here, on
/// the stack or inline, so a call allocates nothing.
#[derive(Debug, Clone)]
pub struct Data {
    nq: usize,
    /// Pose of each independent joint's frame after its motion, in the base frame.
    world_from_joint: [Iso; MAX_DOF],
    /// Axes of the chain's moving joints (mimic joints included, chain order) in the base frame.
    axis_world: [Vector3<f64>; MAX_CHAIN],
    axis_dot: [Vector3<f64>; MAX_CHAIN],
    /// Joint origins in the base frame, and their velocities (chain order).
    origin_world: [Vector3<f64>; MAX_CHAIN],
    origin_vel: [Vector3<f64>; MAX_CHAIN],
    /// Index into the axis arrays of each independent joint.
    slot_of: [usize; MAX_DOF],
    world_from_tool: Iso,
    jacobian: JacobianBuf,
    jacobian_dot: JacobianBuf,
    tool_twist: Vector6<f64>,
}

impl Data {
    /// A workspace for `model`.
    pub fn new(model: &Model) -> Data {
        Data {
            nq: model.nq(),
            world_from_joint: [Iso::identity(); MAX_DOF],
            axis_world: [Vector3::zeros(); MAX_CHAIN],
            axis_dot: [Vector3::zeros(); MAX_CHAIN],
            origin_world: [Vector3::zeros(); MAX_CHAIN],
            origin_vel: [Vector3::zeros(); MAX_CHAIN],
            slot_of: [0; MAX_DOF],
            world_from_tool: Iso::identity(),
            jacobian: JacobianBuf::zeros(),
            jacobian_dot: JacobianBuf::zeros(),
            tool_twist: Vector6::zeros(),
        }
    }

    /// Number of joints this workspace was sized for.
    pub fn nq(&self) -> usize {
        self.nq
    }

    /// Pose of the tool point in the base frame (after the last call).
    pub fn world_from_tool(&self) -> &Iso {
        &self.world_from_tool
    }

    /// Tool point position in the base frame `[m]`.
    pub fn tool_position(&self) -> Vector3<f64> {
        self.world_from_tool.translation.vector
    }

    /// Pose of joint `i`'s frame (after its motion) in the base frame.
    pub fn world_from_joint(&self, i: usize) -> &Iso {
        &self.world_from_joint[i]
    }

    /// Independent joint `i`'s axis in the base frame (after a call that computes the
    /// Jacobian).
    pub fn joint_axis_world(&self, i: usize) -> &Vector3<f64> {
        &self.axis_world[self.slot_of[i]]
    }

    /// The 6×n Jacobian of the tool point (view, no copy).
    pub fn jacobian(&self) -> MatrixView<'_, f64, U6, Dyn, nalgebra::U1, U6> {
        self.jacobian.columns(0, self.nq)
    }

    /// The 6×n time derivative of the Jacobian (view, no copy); valid after [`kinematics`].
    pub fn jacobian_dot(&self) -> MatrixView<'_, f64, U6, Dyn, nalgebra::U1, U6> {
        self.jacobian_dot.columns(0, self.nq)
    }

    /// The full fixed-size buffers (first `nq` columns used; the rest are zero).
    pub fn jacobian_buf(&self) -> (&JacobianBuf, &JacobianBuf) {
        (&self.jacobian, &self.jacobian_dot)
    }

    /// Spatial velocity of the tool point `[v; ω]` = `J q̇` (base axes); valid after
    /// [`kinematics`].
    pub fn tool_twist(&self) -> &Vector6<f64> {
        &self.tool_twist
    }

    /// The Jacobian as a heap matrix (allocates; for callers outside the hot path).
    pub fn jacobian_owned(&self) -> Matrix6xX<f64> {
        self.jacobian().into_owned()
    }
}

fn check(model: &Model, data: &Data, v: &[f64]) -> Result<(), KinematicsError> {
    if v.len() != model.nq() || data.nq != model.nq() {
        return Err(KinematicsError::Dimension {
            expected: model.nq(),
            got: v.len(),
        });
    }
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(KinematicsError::NonFinite { index }),
        None => Ok(()),
    }
}

/// Forward kinematics: the pose of every joint frame and of the tool point for `q`.
pub fn forward_kinematics(
    model: &Model,
    data: &mut Data,
    q: &[f64],
) -> Result<(), KinematicsError> {
    check(model, data, q)?;
    pass::<false, false>(model, data, q, q);
    Ok(())
}

/// Forward kinematics and the Jacobian of the tool point for `q` (no `J̇`).
pub fn jacobian(model: &Model, data: &mut Data, q: &[f64]) -> Result<(), KinematicsError> {
    check(model, data, q)?;
    pass::<true, false>(model, data, q, q);
    Ok(())
}

/// Forward kinematics, the Jacobian and its time derivative at `(q, q̇)`, plus the tool twist,
/// in one pass.
pub fn kinematics(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    qd: &[f64],
) -> Result<(), KinematicsError> {
    check(model, data, q)?;
    check(model, data, qd)?;
    pass::<true, true>(model, data, q, qd);
    Ok(())
}

/// The tool's acceleration at zero joint acceleration for joint velocities `v`, `J̇(q, v)·v`
/// `[m/s², rad/s²]`, at the configuration of the last [`kinematics`] or [`jacobian`] pass on
/// `data` (its joint axes and origins), for any `v` — without a new pass and without touching
/// `data`. Along the joint-space line `q + δ·v` the tool moves as `J·v·δ + ½·J̇(q, v)·v·δ² + …`,
/// so this is the second-order term (the law's curvature test of a weak direction).
///
/// Same equations as the pass (module docs), with `ωᵢ₋₁ = Σ_{k<i} z_k v_k` over the revolute
/// joints before `i` and the velocity of a point `x` carried by body `i − 1`,
/// `Σ_{k<i} z_k × (x − o_k)·v_k` (prismatic: `z_k·v_k`), kept as the running sums
/// `ωᵢ₋₁ × x − Σ (z_k × o_k)·v_k + Σ_prismatic z_k·v_k`: `O(n)`.
/// `v` must have `model.nq()` entries (missing ones count as 0).
pub fn bias_acceleration(model: &Model, data: &Data, v: &[f64]) -> Vector6<f64> {
    let hot = model.hot();
    let hot = &hot[..hot.len().min(MAX_CHAIN)];
    let rate = |k: usize| {
        let j = &hot[k];
        let vi = v.get(j.index).copied().unwrap_or(0.0);
        if j.mimic {
            j.mult * vi
        } else {
            vi
        }
    };
    // The joints before joint k (or all of them) as running sums: ω, Σ (z × o)·ν over the
    // revolute joints, Σ z·ν over the prismatic ones.
    #[derive(Default)]
    struct Sums {
        w: Vector3<f64>,
        moment: Vector3<f64>,
        slide: Vector3<f64>,
    }
    impl Sums {
        fn add(&mut self, prismatic: bool, z: Vector3<f64>, o: Vector3<f64>, nu: f64) {
            if prismatic {
                self.slide += z * nu;
            } else {
                self.w += z * nu;
                self.moment += z.cross(&o) * nu;
            }
        }
        /// The velocity of the point `x` fixed on the body after these joints.
        fn velocity_of(&self, x: &Vector3<f64>) -> Vector3<f64> {
            self.w.cross(x) - self.moment + self.slide
        }
    }
    let pe = data.world_from_tool.translation.vector;
    let mut all = Sums::default();
    for (k, j) in hot.iter().enumerate() {
        all.add(
            j.prismatic,
            data.axis_world[k],
            data.origin_world[k],
            rate(k),
        );
    }
    // the tool point's velocity J·v
    let pe_dot = all.velocity_of(&pe);
    // then, joint by joint, ω and ȯ before it and the J̇ columns times v
    let (mut lin, mut ang) = (Vector3::zeros(), Vector3::zeros());
    let mut before = Sums::default();
    for (k, j) in hot.iter().enumerate() {
        let (z, o, nu) = (data.axis_world[k], data.origin_world[k], rate(k));
        let z_dot = before.w.cross(&z);
        if j.prismatic {
            lin += z_dot * nu;
        } else {
            let o_dot = before.velocity_of(&o);
            lin += (z_dot.cross(&(pe - o)) + z.cross(&(pe_dot - o_dot))) * nu;
            ang += z_dot * nu;
        }
        before.add(j.prismatic, z, o, nu);
    }
    Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
}

/// `m · R_axis(θ)` for a rotation about a local coordinate axis: two columns change.
#[inline(always)]
fn rotate_local(
    m: &Matrix3<f64>,
    code: AxisCode,
    axis: &Unit<Vector3<f64>>,
    s: f64,
    c: f64,
) -> Matrix3<f64> {
    let (m0, m1, m2) = (
        m.column(0).into_owned(),
        m.column(1).into_owned(),
        m.column(2).into_owned(),
    );
    match code {
        AxisCode::X => Matrix3::from_columns(&[m0, m1 * c + m2 * s, m2 * c - m1 * s]),
        AxisCode::Y => Matrix3::from_columns(&[m0 * c - m2 * s, m1, m0 * s + m2 * c]),
        AxisCode::Z => Matrix3::from_columns(&[m0 * c + m1 * s, m1 * c - m0 * s, m2]),
        AxisCode::General => {
            // Rodrigues: R = c·I + s·[a]× + (1 − c)·a aᵀ
            let a = axis.into_inner();
            let r =
                Matrix3::identity() * c + crate::math::skew(&a) * s + a * a.transpose() * (1.0 - c);
            m * r
        }
    }
}

#[inline(always)]
fn pass<const JAC: bool, const JDOT: bool>(model: &Model, data: &mut Data, q: &[f64], qd: &[f64]) {
    let hot = model.hot();
    let hot = &hot[..hot.len().min(MAX_CHAIN)];
    let mut has_mimic = false;
    let mut rot = Matrix3::identity(); // base_from_body(i−1): rotation
    let mut pos = Vector3::zeros(); //                        and origin
    let mut omega = Vector3::zeros(); // angular velocity of body i−1
    let mut vel = Vector3::zeros(); // linear velocity of body i−1's origin
    for (k, j) in hot.iter().enumerate() {
        // A mimic joint follows its master: q = m·q_master + offset, q̇ = m·q̇_master.
        let (qk, qdk) = if j.mimic {
            has_mimic = true;
            (j.mult * q[j.index] + j.offset, j.mult * qd[j.index])
        } else {
            (q[j.index], qd[j.index])
        };
        let (frame_rot, o) = if j.rot_is_identity {
            (rot, pos + rot * j.trans)
        } else {
            (rot * j.rot, pos + rot * j.trans)
        };
        let z = match j.code {
            AxisCode::X => frame_rot.column(0) * j.sign,
            AxisCode::Y => frame_rot.column(1) * j.sign,
            AxisCode::Z => frame_rot.column(2) * j.sign,
            AxisCode::General => frame_rot * j.axis.into_inner(),
        };
        let (body_rot, body_pos) = if j.prismatic {
            (frame_rot, o + z * qk)
        } else {
            let (s, c) = crate::math::sin_cos(j.sign * qk);
            (rotate_local(&frame_rot, j.code, &j.axis, s, c), o)
        };
        if !j.mimic {
            data.world_from_joint[j.index] = Iso::from_parts(
                Translation3::from(body_pos),
                Rotation3::from_matrix_unchecked(body_rot),
            );
            data.slot_of[j.index] = k;
        }
        if JAC {
            data.axis_world[k] = z;
            data.origin_world[k] = o;
        }
        if JDOT {
            // o is fixed on body i−1: ȯ = v(i−1) + ω(i−1) × (o − origin(i−1)).
            let v_o = vel + omega.cross(&(o - pos));
            let zdot = omega.cross(&z);
            data.origin_vel[k] = v_o;
            data.axis_dot[k] = zdot;
            if j.prismatic {
                vel = v_o + zdot * qk + z * qdk;
            } else {
                vel = v_o;
                omega += z * qdk;
            }
        }
        rot = body_rot;
        pos = body_pos;
    }
    let tool = model.last_from_tool();
    let pe = pos + rot * tool.translation.vector;
    data.world_from_tool = Iso::from_parts(
        Translation3::from(pe),
        Rotation3::from_matrix_unchecked(rot * tool.rotation.matrix()),
    );
    if !JAC {
        return;
    }
    let ve = vel + omega.cross(&(pe - pos));
    // Independent joints first (each writes its column), then the mimic joints add theirs,
    // times the multiplier, into their master's: J_master = Σ m·J_k over the joints it drives.
    for pass_mimic in [false, true] {
        if pass_mimic && !has_mimic {
            break;
        }
        for (k, j) in hot.iter().enumerate() {
            if j.mimic != pass_mimic {
                continue;
            }
            let z = data.axis_world[k];
            let (jv, jw) = if j.prismatic {
                (z, Vector3::zeros())
            } else {
                (z.cross(&(pe - data.origin_world[k])), z)
            };
            let i = j.index;
            let mut col = data.jacobian.fixed_view_mut::<6, 1>(0, i);
            if j.mimic {
                col.fixed_rows_mut::<3>(0).axpy(j.mult, &jv, 1.0);
                col.fixed_rows_mut::<3>(3).axpy(j.mult, &jw, 1.0);
            } else {
                col.fixed_rows_mut::<3>(0).copy_from(&jv);
                col.fixed_rows_mut::<3>(3).copy_from(&jw);
            }
            if JDOT {
                let zd = data.axis_dot[k];
                let (dv, dw) = if j.prismatic {
                    (zd, Vector3::zeros())
                } else {
                    (
                        zd.cross(&(pe - data.origin_world[k]))
                            + z.cross(&(ve - data.origin_vel[k])),
                        zd,
                    )
                };
                let mut dcol = data.jacobian_dot.fixed_view_mut::<6, 1>(0, i);
                if j.mimic {
                    dcol.fixed_rows_mut::<3>(0).axpy(j.mult, &dv, 1.0);
                    dcol.fixed_rows_mut::<3>(3).axpy(j.mult, &dw, 1.0);
                } else {
                    dcol.fixed_rows_mut::<3>(0).copy_from(&dv);
                    dcol.fixed_rows_mut::<3>(3).copy_from(&dw);
                }
            }
        }
    }
    if JDOT {
        data.tool_twist.fixed_rows_mut::<3>(0).copy_from(&ve);
        data.tool_twist.fixed_rows_mut::<3>(3).copy_from(&omega);
    }
}
