//! What a replay shows: views, size, frame rate, title.

#[allow(unused_imports)]
use super::*;

/// What a replay shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// The perspective view and the three orthographic views, 2 × 2.
    Quad,
    /// Perspective, from the front right, above.
    Perspective,
    /// Orthographic along +y: x to the right, z up.
    Front,
    /// Orthographic along −x: y to the right, z up.
    Side,
    /// Orthographic from above: x to the right, y up.
    Top,
}

impl View {
    pub(super) fn title(self) -> &'static str {
        match self {
            View::Quad | View::Perspective => "perspective",
            View::Front => "front (x right, z up)",
            View::Side => "side (y right, z up)",
            View::Top => "top (x right, y up)",
        }
    }
}

/// How a replay is drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOptions {
    /// Image width `[px]`.
    pub width: u32,
    /// Image height `[px]`.
    pub height: u32,
    /// The view(s).
    pub view: View,
    /// Frames per second of the GIF.
    pub fps: f64,
    /// Longest playing time `[s]`: a longer run is sped up to fit.
    pub max_seconds: f64,
    /// Shown in the header (the run's name).
    pub title: String,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            width: 640,
            height: 480,
            view: View::Quad,
            fps: 25.0,
            max_seconds: 15.0,
            title: String::new(),
        }
    }
}

impl ReplayOptions {
    pub(super) fn check(&self) -> Result<(), ReplayError> {
        if !(160..=4096).contains(&self.width) || !(120..=4096).contains(&self.height) {
            return Err(ReplayError::Options(format!(
                "replay size {}x{}: expected 160..4096 x 120..4096 pixels",
                self.width, self.height
            )));
        }
        if !(self.fps.is_finite() && (1.0..=100.0).contains(&self.fps)) {
            return Err(ReplayError::Options(format!(
                "replay fps {}: expected 1 to 100",
                self.fps
            )));
        }
        if !(self.max_seconds.is_finite() && self.max_seconds > 0.0) {
            return Err(ReplayError::Options(format!(
                "replay length {} s: expected > 0",
                self.max_seconds
            )));
        }
        Ok(())
    }
}

/// The drawing's colours.
pub mod colors {
    use plotters::style::RGBColor;
    /// Background.
    pub const BACKGROUND: RGBColor = RGBColor(255, 255, 255);
    /// Panel borders.
    pub const BORDER: RGBColor = RGBColor(190, 190, 190);
    /// Grid lines.
    pub const GRID: RGBColor = RGBColor(228, 228, 228);
    /// Text.
    pub const TEXT: RGBColor = RGBColor(40, 40, 40);
    /// Link segments.
    pub const LINK: RGBColor = RGBColor(70, 70, 70);
    /// Joint markers (one per joint frame origin).
    pub const JOINT: RGBColor = RGBColor(255, 140, 0);
    /// Joint axes (through the markers).
    pub const JOINT_AXIS: RGBColor = RGBColor(150, 80, 0);
    /// The robot's base.
    pub const BASE: RGBColor = RGBColor(120, 120, 120);
    /// The tool's path.
    pub const TOOL_TRAIL: RGBColor = RGBColor(40, 110, 200);
    /// The target's ring.
    pub const TARGET: RGBColor = RGBColor(200, 30, 150);
    /// The target's path.
    pub const TARGET_TRAIL: RGBColor = RGBColor(240, 160, 215);
    /// x axes.
    pub const AXIS_X: RGBColor = RGBColor(220, 40, 30);
    /// y axes.
    pub const AXIS_Y: RGBColor = RGBColor(30, 160, 50);
    /// z axes.
    pub const AXIS_Z: RGBColor = RGBColor(30, 60, 230);
    /// Every colour above.
    pub const ALL: [RGBColor; 14] = [
        BACKGROUND,
        BORDER,
        GRID,
        TEXT,
        LINK,
        JOINT,
        JOINT_AXIS,
        BASE,
        TOOL_TRAIL,
        TARGET,
        TARGET_TRAIL,
        AXIS_X,
        AXIS_Y,
        AXIS_Z,
    ];
}
