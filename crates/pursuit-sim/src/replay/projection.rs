//! Projections (perspective and orthographic), panels, the stick figure.

#[allow(unused_imports)]
use super::*;

#[derive(Debug, Clone)]
pub(super) enum Proj {
    /// Screen coordinates (a, b) = (p·h, p·v).
    Ortho { h: Vector3<f64>, v: Vector3<f64> },
    /// Pinhole camera at `eye`.
    Persp {
        eye: Vector3<f64>,
        right: Vector3<f64>,
        up: Vector3<f64>,
        fwd: Vector3<f64>,
    },
}

impl Proj {
    /// Unscaled screen coordinates, b up.
    pub(super) fn raw(&self, p: &Vector3<f64>) -> (f64, f64) {
        match self {
            Proj::Ortho { h, v } => (p.dot(h), p.dot(v)),
            Proj::Persp {
                eye,
                right,
                up,
                fwd,
            } => {
                let d = p - eye;
                let z = d.dot(fwd).max(1e-6);
                (d.dot(right) / z, d.dot(up) / z)
            }
        }
    }
}

/// One panel of the image: a view with a projection fixed for the whole replay.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Which view.
    pub view: View,
    /// Left edge `[px]`.
    pub x: i32,
    /// Top edge `[px]`.
    pub y: i32,
    /// Width `[px]`.
    pub w: i32,
    /// Height `[px]`.
    pub h: i32,
    pub(super) proj: Proj,
    pub(super) scale: f64,
    pub(super) cx: f64,
    pub(super) cy: f64,
    pub(super) grid: f64,
    pub(super) lo: Vector3<f64>,
    pub(super) hi: Vector3<f64>,
}

impl Panel {
    /// Pixel position (x right, y down, image coordinates) of the point `p` (base frame `[m]`).
    pub fn project_f(&self, p: &Vector3<f64>) -> (f64, f64) {
        let (a, b) = self.proj.raw(p);
        (self.cx + self.scale * a, self.cy - self.scale * b)
    }

    /// [`Panel::project_f`] rounded to the pixel the drawing uses.
    pub fn project(&self, p: &Vector3<f64>) -> (i32, i32) {
        let (x, y) = self.project_f(p);
        (x.round() as i32, y.round() as i32)
    }
}

/// Height of the header strip (time, |e|, title) `[px]`.
pub(super) const HEADER: i32 = 18;
/// Panel title strip `[px]`.
pub(super) const TITLE: i32 = 15;
pub(super) const MARGIN: i32 = 6;

/// The points of the stick figure at `q`: the base origin, each movable joint's frame origin
/// (from `data` after forward kinematics) and the tool point; and the tool's orientation.
pub fn stick_figure(
    model: &Model,
    data: &mut Data,
    q: &[f64],
) -> Option<(Vec<Vector3<f64>>, Rotation3<f64>)> {
    forward_kinematics(model, data, q).ok()?;
    let n = model.nq();
    let mut pts = Vec::with_capacity(n + 2);
    pts.push(Vector3::zeros());
    for i in 0..n {
        pts.push(data.world_from_joint(i).translation.vector);
    }
    pts.push(data.tool_position());
    Some((pts, data.world_from_tool().rotation))
}

pub(super) struct Figure {
    /// Base, joints, tool.
    pub(super) points: Vec<Vector3<f64>>,
    /// Each joint's axis (unit, base frame).
    pub(super) joint_axes: Vec<Vector3<f64>>,
    pub(super) tool_rot: Rotation3<f64>,
}

/// Receives each drawn frame: its number, its RGB pixels and the previous frame's (the
/// background, without the robot, for the first frame).
pub(super) type FrameSink<'a> = dyn FnMut(usize, &[u8], &[u8]) -> Result<(), ReplayError> + 'a;
