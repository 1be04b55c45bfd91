//! The target block: the desired tool motion `r_d(t)`, `ṙ_d(t)`, `r̈_d(t)` of the paper's Fig. 1.
//!
//! A [`TargetLaw`] is one of
//! - **expressions** in `t` (seconds): three for the position `[m]` and optionally three for the
//!   orientation as roll-pitch-yaw `[rad]` (fixed axes X-Y-Z as in URDF:
//!   `R = Rz(yaw)·Ry(pitch)·Rx(roll)`). First and second derivatives are **exact**: every
//!   expression is compiled to a small postfix program evaluated on second-order dual numbers
//!   (`num_dual::Dual2`, forward-mode automatic differentiation). No finite differences.
//! - **timestamped samples** (CSV `t,x,y,z[,roll,pitch,yaw]`) interpolated by a natural cubic
//!   spline (C², so velocity and acceleration are continuous); outside the sampled time range
//!   the law holds the end sample at rest.
//! - a **fixed** pose.
//!
//! Angular motion from roll-pitch-yaw `(α, β, γ)` (roll, pitch, yaw), base axes:
//!
//! ```text
//! ω = E(β, γ)·(α̇, β̇, γ̇)        E = [ cβ·cγ  −sγ  0 ]
//! ω̇ = E·(α̈, β̈, γ̈) + Ė·(α̇, β̇, γ̇)     [ cβ·sγ   cγ  0 ]
//!                                    [ −sβ      0   1 ]
//! ```
//!
//! (columns: the X axis after yaw and pitch, the Y axis after yaw, the Z axis).
//!
//! # Expression language
//! - numbers `1`, `0.5`, `.5`, `1e-3`; the variable `t` (no other identifier is a variable);
//!   constants `pi`, `tau` (= 2π), `e`;
//! - operators `+ - * /`, power `^` (also `**`), unary `+ -`; `^` is right-associative and binds
//!   tighter than unary minus: `-t^2 = -(t^2)`, `2^3^2 = 2^9`, `2^-t` is allowed;
//! - functions `sin cos tan asin acos atan sinh cosh tanh exp ln log (= ln) log10 log2 sqrt cbrt
//!   abs` of one argument, `atan2(y, x)` and `pow(x, y)`.
//!
//! `abs` is not differentiable at 0 (the derivative taken there is that of `+x`); `x^y` with a
//! non-constant exponent needs `x > 0`. Such cases, like `ln(0)` or `1/0`, give non-finite values,
//! never a panic: check [`TargetState::is_finite`].

use std::f64::consts::{E, PI, TAU};
use std::fmt;
use std::path::Path;
use std::str::FromStr;

use nalgebra::{Matrix3, Rotation3, Vector3};
use num_dual::{Dual2, DualNum};
use pursuit_core::TargetState;

type D2 = Dual2<f64>;

// ------------------------------------------------------------------------------------------------
// Public types
// ------------------------------------------------------------------------------------------------

/// Value and first two time derivatives of a scalar function at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Jet {
    /// `f(t)`.
    pub value: f64,
    /// `df/dt`.
    pub first: f64,
    /// `d²f/dt²`.
    pub second: f64,
}

/// Which expression of a law an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Component {
    /// `position[i]`, i = 0 (x), 1 (y), 2 (z).
    Position(usize),
    /// `rpy[i]`, i = 0 (roll), 1 (pitch), 2 (yaw).
    Rpy(usize),
}

impl fmt::Display for Component {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Component::Position(i) => write!(f, "position[{i}]"),
            Component::Rpy(i) => write!(f, "rpy[{i}]"),
        }
    }
}

/// Why an expression was rejected. Columns are 1-based and count characters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ExprError {
    /// Empty or blank text.
    #[error("empty expression")]
    Empty,
    /// An identifier that is neither `t`, a constant nor a function.
    #[error("unknown variable '{name}' at column {column} (the only variable is 't')")]
    UnknownVariable {
        /// The identifier.
        name: String,
        /// Its column.
        column: usize,
    },
    /// `name(...)` with an unknown function name.
    #[error("unknown function '{name}' at column {column}")]
    UnknownFunction {
        /// The name.
        name: String,
        /// Its column.
        column: usize,
    },
    /// A function name not followed by `(`.
    #[error("function '{name}' at column {column} needs parentheses: {name}(...)")]
    MissingCall {
        /// The name.
        name: String,
        /// Its column.
        column: usize,
    },
    /// A function called with the wrong number of arguments.
    #[error("function '{name}' at column {column} takes {expected} argument(s), got {found}")]
    Arity {
        /// The function.
        name: String,
        /// Its column.
        column: usize,
        /// Arguments it takes.
        expected: usize,
        /// Arguments given.
        found: usize,
    },
    /// A character that starts no token.
    #[error("unexpected character '{ch}' at column {column}")]
    UnexpectedChar {
        /// The character.
        ch: char,
        /// Its column.
        column: usize,
    },
    /// A malformed number such as `1.2.3`.
    #[error("invalid number '{text}' at column {column}")]
    InvalidNumber {
        /// The text.
        text: String,
        /// Its column.
        column: usize,
    },
    /// `(` without its `)`.
    #[error("unbalanced parenthesis: '(' at column {column} is never closed")]
    UnclosedParen {
        /// Column of the `(`.
        column: usize,
    },
    /// `)` without a `(`.
    #[error("unbalanced parenthesis: ')' at column {column} has no matching '('")]
    UnmatchedParen {
        /// Column of the `)`.
        column: usize,
    },
    /// Any other syntax error: what was expected and what was found.
    #[error("expected {expected} at column {column}, found {found}")]
    Unexpected {
        /// What the grammar allows here.
        expected: &'static str,
        /// The token found (quoted) or `end of expression`.
        found: String,
        /// Its column.
        column: usize,
    },
    /// Nesting (parentheses, calls, unary operators, powers) deeper than `max`.
    #[error("expression nested deeper than {max} levels at column {column}")]
    TooDeep {
        /// The limit.
        max: usize,
        /// Where it was exceeded.
        column: usize,
    },
    /// More intermediate values alive at once than the evaluator holds.
    #[error("expression too complex: {needed} intermediate values, at most {max}")]
    TooComplex {
        /// Values needed.
        needed: usize,
        /// The limit.
        max: usize,
    },
}

/// Why a target law could not be built. `Display` is a complete one-line message (no source
/// chain); the fields let a caller (e.g. the scenario loader) prefix its own context.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TargetLawError {
    /// An expression did not parse.
    #[error("{component} = \"{expression}\": {error}")]
    Expression {
        /// Which expression.
        component: Component,
        /// Its text.
        expression: String,
        /// What is wrong.
        error: ExprError,
    },
    /// A sample file could not be read.
    #[error("{file}: cannot read: {error}")]
    Io {
        /// The path as given.
        file: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A sample file is malformed.
    #[error("{file}:{line}: {problem}")]
    Csv {
        /// The file (or the `source_name` given to [`TargetLaw::from_csv_str`]).
        file: String,
        /// 1-based line of the problem.
        line: usize,
        /// What is wrong.
        problem: CsvProblem,
    },
}

/// What is wrong in a sample file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CsvProblem {
    /// No header line.
    #[error("empty file: expected the header t,x,y,z[,roll,pitch,yaw]")]
    Empty,
    /// A required column is absent (`roll`, `pitch`, `yaw` are required once one is present).
    #[error("missing column '{column}' (the header is t,x,y,z[,roll,pitch,yaw])")]
    MissingColumn {
        /// The column.
        column: &'static str,
    },
    /// A header name that is not one of `t x y z roll pitch yaw`.
    #[error("unknown column '{column}' (the header is t,x,y,z[,roll,pitch,yaw])")]
    UnknownColumn {
        /// The name as written.
        column: String,
    },
    /// A column named twice.
    #[error("column '{column}' appears twice")]
    DuplicateColumn {
        /// The name.
        column: String,
    },
    /// A row with another number of fields than the header.
    #[error("{found} fields, the header has {expected}")]
    FieldCount {
        /// Fields in the header.
        expected: usize,
        /// Fields in this row.
        found: usize,
    },
    /// A field that is not a number.
    #[error("non-numeric value '{value}' in column '{column}'")]
    NonNumeric {
        /// The column.
        column: &'static str,
        /// The field as written.
        value: String,
    },
    /// `nan` or `inf`.
    #[error("non-finite value '{value}' in column '{column}'")]
    NonFinite {
        /// The column.
        column: &'static str,
        /// The field as written.
        value: String,
    },
    /// `t` not strictly greater than on the previous row.
    #[error("time not increasing: t = {time} after t = {previous}")]
    TimeNotIncreasing {
        /// `t` of the previous row.
        previous: f64,
        /// `t` of this row.
        time: f64,
    },
    /// A position farther than [`MAX_SAMPLE_POSITION`] from the base, or an angle larger than
    /// [`MAX_SAMPLE_ANGLE`].
    #[error("value {value:e} in column '{column}' is outside ±{limit:e}")]
    OutOfRange {
        /// The column.
        column: &'static str,
        /// The value.
        value: f64,
        /// The bound.
        limit: f64,
    },
    /// Two rows closer in time than [`MIN_SAMPLE_SPACING`].
    #[error(
        "rows {spacing:e} s apart (t = {time} after t = {previous}): at least {min:e} s needed"
    )]
    TooClose {
        /// `t` of the previous row.
        previous: f64,
        /// `t` of this row.
        time: f64,
        /// Their spacing `[s]`.
        spacing: f64,
        /// [`MIN_SAMPLE_SPACING`].
        min: f64,
    },
    /// The spline through the samples moves faster than a target can (a jump between close
    /// rows): its velocity or acceleration at this row exceeds the bound.
    #[error("the spline's {what} at this row is {value:e}, more than {limit:e} (a jump between close rows?)")]
    Derivative {
        /// What (e.g. `velocity of x, m/s`).
        what: &'static str,
        /// The value.
        value: f64,
        /// The bound.
        limit: f64,
    },
    /// Fewer data rows than the spline needs (reported at the last line).
    #[error("{rows} data row(s), at least {min} needed")]
    TooFewRows {
        /// Data rows found.
        rows: usize,
        /// Minimum.
        min: usize,
    },
    /// A syntax error reported by the CSV reader.
    #[error("malformed CSV: {message}")]
    Malformed {
        /// The reader's message.
        message: String,
    },
}

/// Minimum number of data rows of a sample file.
pub const MIN_SAMPLES: usize = 4;

/// Largest position coordinate of a sample `[m]` (10 km: anything beyond is not a target a
/// robot pursues, but a unit or data error).
pub const MAX_SAMPLE_POSITION: f64 = 1e4;
/// Largest angle of a sample `[rad]` (before unwrapping: a thousand turns).
pub const MAX_SAMPLE_ANGLE: f64 = 2e3 * std::f64::consts::PI;
/// Largest time of a sample `[s]` (a year).
pub const MAX_SAMPLE_TIME: f64 = 3.2e7;

/// Least time between two rows of a sample file `[s]` (1 µs: a 1 MHz pose stream; no camera,
/// tracker or log samples faster, and a spline through closer rows turns noise into huge
/// derivatives).
pub const MIN_SAMPLE_SPACING: f64 = 1e-6;

/// Bounds of a sample law's derivatives at the samples: `|ṙ| ≤ 100 m/s`, `|r̈| ≤ 10⁵ m/s²`,
/// angle rates `≤ 10³ rad/s`, angle accelerations `≤ 10⁶ rad/s²` (a target moving faster is a
/// data error: a jump between rows, a wrong time column).
pub const MAX_SAMPLE_DERIVATIVES: [f64; 4] = [100.0, 1e5, 1e3, 1e6];

/// Maximum nesting depth of an expression.
pub const MAX_EXPR_DEPTH: usize = 64;

/// Maximum number of intermediate values of an expression.
const MAX_STACK: usize = 128;

/// A law of the target's motion; [`TargetLaw::sample`] gives the [`TargetState`] at time `t`.
#[derive(Debug, Clone)]
pub enum TargetLaw {
    /// Expressions in `t` with exact derivatives.
    Expr(ExprLaw),
    /// Timestamped samples through a natural cubic spline.
    Samples(SampleLaw),
    /// A pose at rest: `sample` returns it with zero velocity and acceleration.
    Fixed {
        /// Position `[m]`.
        position: Vector3<f64>,
        /// Orientation `world_from_target`; `None` for a position-only task (identity returned).
        orientation: Option<Rotation3<f64>>,
    },
}

impl TargetLaw {
    /// Law from expressions in `t`: `position` = x(t), y(t), z(t) `[m]`; `rpy` = roll(t),
    /// pitch(t), yaw(t) `[rad]` (fixed axes X-Y-Z) or `None` for a position-only task.
    ///
    /// Errors: [`TargetLawError::Expression`] naming the first bad component.
    pub fn from_expressions<S: AsRef<str>>(
        position: &[S; 3],
        rpy: Option<&[S; 3]>,
    ) -> Result<TargetLaw, TargetLawError> {
        let parse3 = |texts: &[S; 3], component: fn(usize) -> Component| {
            let one = |i: usize| {
                let text = texts[i].as_ref();
                Expression::parse(text).map_err(|error| TargetLawError::Expression {
                    component: component(i),
                    expression: text.to_string(),
                    error,
                })
            };
            Ok::<_, TargetLawError>([one(0)?, one(1)?, one(2)?])
        };
        let position = parse3(position, Component::Position)?;
        let rpy = match rpy {
            Some(texts) => Some(parse3(texts, Component::Rpy)?),
            None => None,
        };
        Ok(TargetLaw::Expr(ExprLaw { position, rpy }))
    }

    /// Law from a CSV file of samples (see [`TargetLaw::from_csv_str`]); errors name the path.
    pub fn from_csv_file(path: impl AsRef<Path>) -> Result<TargetLaw, TargetLawError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| TargetLawError::Io {
            file: file.clone(),
            error,
        })?;
        TargetLaw::from_csv_str(&text, &file)
    }

    /// Law from CSV text: a header naming the columns `t,x,y,z` and optionally `roll,pitch,yaw`
    /// (any order, case-insensitive; seconds, metres, radians), then at least [`MIN_SAMPLES`] rows
    /// with strictly increasing `t`. Blank lines and lines starting with `#` are skipped; fields
    /// may be padded with spaces. `source_name` names the text in errors.
    ///
    /// Interpolation: a natural cubic spline per coordinate (C²; zero second derivative at the
    /// first and last sample). Angles are unwrapped first (steps larger than π between rows are
    /// taken as wrap-arounds), so a yaw going through ±π turns smoothly. For `t` outside
    /// `[t_first, t_last]` the law holds the first/last sample with zero velocity and acceleration
    /// (a velocity step at the ends of the range is then the caller's choice to avoid).
    ///
    /// Errors: [`TargetLawError::Csv`] with the line and the [`CsvProblem`].
    pub fn from_csv_str(text: &str, source_name: &str) -> Result<TargetLaw, TargetLawError> {
        parse_csv(text)
            .map(TargetLaw::Samples)
            .map_err(|(line, problem)| TargetLawError::Csv {
                file: source_name.to_string(),
                line,
                problem,
            })
    }

    /// A pose at rest.
    pub fn fixed(position: Vector3<f64>, orientation: Option<Rotation3<f64>>) -> TargetLaw {
        TargetLaw::Fixed {
            position,
            orientation,
        }
    }

    /// True if the law prescribes an orientation (a 6-D task); otherwise the orientation part of
    /// [`TargetLaw::sample`] is the identity at rest.
    pub fn has_orientation(&self) -> bool {
        match self {
            TargetLaw::Expr(law) => law.rpy.is_some(),
            TargetLaw::Samples(law) => law.rpy.is_some(),
            TargetLaw::Fixed { orientation, .. } => orientation.is_some(),
        }
    }

    /// The sampled time range `[t_first, t_last]` of a [`TargetLaw::Samples`] law, else `None`.
    pub fn time_range(&self) -> Option<(f64, f64)> {
        match self {
            TargetLaw::Samples(law) => Some(law.time_range()),
            _ => None,
        }
    }

    /// The target at time `t` `[s]`: position, velocity, acceleration, orientation, angular
    /// velocity and acceleration (base axes). Never panics and does not allocate; a law that is
    /// undefined at `t` (e.g. `ln(t)` at 0) gives non-finite components, to be checked with
    /// [`TargetState::is_finite`].
    pub fn sample(&self, t: f64) -> TargetState {
        match self {
            TargetLaw::Expr(law) => law.sample(t),
            TargetLaw::Samples(law) => law.sample(t),
            TargetLaw::Fixed {
                position,
                orientation,
            } => TargetState {
                orientation: orientation.unwrap_or_else(Rotation3::identity),
                ..TargetState::at_rest(*position)
            },
        }
    }
}

/// The target's state from its position components and, for a pose target, its roll, pitch and
/// yaw (each with its first two time derivatives): the one assembly of a [`TargetState`] for the
/// expression and the sample laws.
pub(crate) fn state_from_jets(xyz: [Jet; 3], rpy: Option<[Jet; 3]>) -> TargetState {
    let [x, y, z] = xyz;
    let mut state = TargetState {
        position: Vector3::new(x.value, y.value, z.value),
        velocity: Vector3::new(x.first, y.first, z.first),
        acceleration: Vector3::new(x.second, y.second, z.second),
        ..TargetState::at_rest(Vector3::zeros())
    };
    if let Some([roll, pitch, yaw]) = rpy {
        let (r, w, dw) = rotation_from_rpy(roll, pitch, yaw);
        state.orientation = r;
        state.angular_velocity = w;
        state.angular_acceleration = dw;
    }
    state
}

/// Orientation, angular velocity and angular acceleration (base axes) from roll, pitch, yaw and
/// their derivatives (fixed axes X-Y-Z: `R = Rz(yaw)·Ry(pitch)·Rx(roll)`); equations in the
/// module documentation.
pub fn rotation_from_rpy(
    roll: Jet,
    pitch: Jet,
    yaw: Jet,
) -> (Rotation3<f64>, Vector3<f64>, Vector3<f64>) {
    let (sr, cr) = roll.value.sin_cos();
    let (sp, cp) = pitch.value.sin_cos();
    let (sy, cy) = yaw.value.sin_cos();
    let r = Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    );
    let (da, db, dg) = (roll.first, pitch.first, yaw.first);
    let (dda, ddb, ddg) = (roll.second, pitch.second, yaw.second);
    // Columns of E: X after yaw·pitch, Y after yaw, Z.
    let ex = Vector3::new(cp * cy, cp * sy, -sp);
    let ey = Vector3::new(-sy, cy, 0.0);
    let ez = Vector3::z();
    let omega = ex * da + ey * db + ez * dg;
    // Ė columns: d(ex)/dt and d(ey)/dt.
    let dex = Vector3::new(
        -sp * cy * db - cp * sy * dg,
        -sp * sy * db + cp * cy * dg,
        -cp * db,
    );
    let dey = Vector3::new(-cy * dg, -sy * dg, 0.0);
    let omega_dot = ex * dda + ey * ddb + ez * ddg + dex * da + dey * db;
    (Rotation3::from_matrix_unchecked(r), omega, omega_dot)
}

mod expr;
mod lex;
mod parse;
mod samples;
#[cfg(test)]
mod tests;

#[allow(unused_imports)]
use expr::*;
#[allow(unused_imports)]
use lex::*;
#[allow(unused_imports)]
use parse::*;
pub use samples::SampleLaw;
#[allow(unused_imports)]
use samples::*;
