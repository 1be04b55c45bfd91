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

// ------------------------------------------------------------------------------------------------
// Expression laws
// ------------------------------------------------------------------------------------------------

/// A law given by expressions in `t`; built by [`TargetLaw::from_expressions`].
#[derive(Debug, Clone)]
pub struct ExprLaw {
    position: [Expression; 3],
    rpy: Option<[Expression; 3]>,
}

impl ExprLaw {
    /// The position expressions x, y, z.
    pub fn position(&self) -> &[Expression; 3] {
        &self.position
    }

    /// The roll, pitch, yaw expressions, if any.
    pub fn rpy(&self) -> Option<&[Expression; 3]> {
        self.rpy.as_ref()
    }

    fn sample(&self, t: f64) -> TargetState {
        let [x, y, z] = [0, 1, 2].map(|i| self.position[i].eval(t));
        let mut state = TargetState {
            position: Vector3::new(x.value, y.value, z.value),
            velocity: Vector3::new(x.first, y.first, z.first),
            acceleration: Vector3::new(x.second, y.second, z.second),
            ..TargetState::at_rest(Vector3::zeros())
        };
        if let Some(rpy) = &self.rpy {
            let (r, w, dw) = rotation_from_rpy(rpy[0].eval(t), rpy[1].eval(t), rpy[2].eval(t));
            state.orientation = r;
            state.angular_velocity = w;
            state.angular_acceleration = dw;
        }
        state
    }
}

/// A compiled scalar expression in `t` (see the module documentation for the language).
#[derive(Debug, Clone)]
pub struct Expression {
    source: String,
    program: Vec<Op>,
    stack: usize,
}

impl Expression {
    /// Parse and compile `text`. Constant sub-expressions are folded.
    pub fn parse(text: &str) -> Result<Expression, ExprError> {
        let tokens = lex(text)?;
        if tokens.len() == 1 {
            return Err(ExprError::Empty);
        }
        let mut parser = Parser {
            text,
            tokens,
            pos: 0,
            out: Vec::new(),
            depth: 0,
            open_parens: 0,
        };
        parser.expr()?;
        let tok = parser.peek();
        match tok.kind {
            Tok::End => {}
            Tok::RParen => {
                return Err(ExprError::UnmatchedParen {
                    column: column_of(text, tok.at),
                })
            }
            _ => return Err(parser.unexpected("an operator or the end of the expression")),
        }
        let program = fuse(parser.out);
        let stack = stack_depth(&program);
        if stack > MAX_STACK {
            return Err(ExprError::TooComplex {
                needed: stack,
                max: MAX_STACK,
            });
        }
        Ok(Expression {
            source: text.to_string(),
            program,
            stack,
        })
    }

    /// The text it was parsed from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// True if the expression does not depend on `t`.
    pub fn is_constant(&self) -> bool {
        matches!(self.program.as_slice(), [Op::Push(Leaf::Const(_))])
    }

    /// Value and exact first and second derivatives at `t`.
    pub fn eval(&self, t: f64) -> Jet {
        let d = if self.stack <= 4 {
            run::<4>(&self.program, t)
        } else {
            run::<MAX_STACK>(&self.program, t)
        };
        Jet {
            value: d.re,
            first: d.v1,
            second: d.v2,
        }
    }
}

impl FromStr for Expression {
    type Err = ExprError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Expression::parse(s)
    }
}

impl fmt::Display for Expression {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.source)
    }
}

// --- compiled form ---

#[derive(Debug, Clone, Copy, PartialEq)]
enum Leaf {
    T,
    /// `t·a + b`
    Linear(f64, f64),
    Const(f64),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Func {
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Sinh,
    Cosh,
    Tanh,
    Exp,
    Ln,
    Log10,
    Log2,
    Sqrt,
    Cbrt,
    Abs,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Unary {
    Neg,
    /// `x + c`
    AddC(f64),
    /// `c − x`
    CSub(f64),
    /// `x · c`
    MulC(f64),
    /// `x · a + b`
    Affine(f64, f64),
    /// `x / c`
    DivC(f64),
    /// `c / x`
    CDiv(f64),
    /// `x ^ c`
    PowC(f64),
    /// `c ^ x`
    CPow(f64),
    Func(Func),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Atan2,
}

/// Postfix instruction.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Op {
    Push(Leaf),
    Unary(Unary),
    Binary(Binary),
}

fn stack_depth(program: &[Op]) -> usize {
    let (mut depth, mut max) = (0usize, 0usize);
    for op in program {
        match op {
            Op::Push(_) => {
                depth += 1;
                max = max.max(depth);
            }
            Op::Unary(_) => {}
            Op::Binary(_) => depth = depth.saturating_sub(1),
        }
    }
    max
}

/// Evaluate a postfix program on dual numbers, the top of the stack kept in `top`. `N` must be
/// at least the program's stack depth (checked by the caller; the first push spills a dummy);
/// the program is well formed by construction (the parser emits it).
fn run<const N: usize>(program: &[Op], t: f64) -> D2 {
    let mut stack = [D2::from_re(0.0); N];
    let mut sp = 0usize;
    let mut top = D2::from_re(0.0);
    for op in program {
        match *op {
            Op::Push(leaf) => {
                stack[sp] = top;
                sp += 1;
                top = match leaf {
                    Leaf::T => D2::new(t, 1.0, 0.0),
                    Leaf::Linear(a, b) => D2::new(t * a + b, a, 0.0),
                    Leaf::Const(c) => D2::from_re(c),
                };
            }
            Op::Unary(u) => top = apply_unary(u, top),
            Op::Binary(b) => {
                sp -= 1;
                top = apply_binary(b, stack[sp], top);
            }
        }
    }
    top
}

/// Fuse `t·a`, `t + b`, `(t·a) + b` into one push and `x·a + b` into one step; the results are
/// bit-identical to the unfused program (same operations, same order).
fn fuse(program: Vec<Op>) -> Vec<Op> {
    let mut out: Vec<Op> = Vec::with_capacity(program.len());
    for op in program {
        let fused = match (out.last().copied(), op) {
            (Some(Op::Push(Leaf::T)), Op::Unary(Unary::MulC(a))) => {
                Some(Op::Push(Leaf::Linear(a, 0.0)))
            }
            (Some(Op::Push(Leaf::T)), Op::Unary(Unary::AddC(b))) => {
                Some(Op::Push(Leaf::Linear(1.0, b)))
            }
            (Some(Op::Push(Leaf::Linear(a, 0.0))), Op::Unary(Unary::AddC(b))) => {
                Some(Op::Push(Leaf::Linear(a, b)))
            }
            (Some(Op::Unary(Unary::MulC(a))), Op::Unary(Unary::AddC(b))) => {
                Some(Op::Unary(Unary::Affine(a, b)))
            }
            _ => None,
        };
        match fused {
            Some(f) => {
                out.pop();
                out.push(f);
            }
            None => out.push(op),
        }
    }
    out
}

#[inline]
fn apply_unary(u: Unary, x: D2) -> D2 {
    match u {
        Unary::Neg => -x,
        Unary::AddC(c) => D2::new(x.re + c, x.v1, x.v2),
        Unary::CSub(c) => D2::new(c - x.re, -x.v1, -x.v2),
        Unary::MulC(c) => D2::new(x.re * c, x.v1 * c, x.v2 * c),
        Unary::Affine(a, b) => D2::new(x.re * a + b, x.v1 * a, x.v2 * a),
        Unary::DivC(c) => D2::new(x.re / c, x.v1 / c, x.v2 / c),
        Unary::CDiv(c) => x.recip() * c,
        Unary::PowC(n) => pow_const(x, n),
        Unary::CPow(c) => {
            let ln_c = c.ln();
            let f0 = c.powf(x.re);
            chain(x, f0, f0 * ln_c, f0 * ln_c * ln_c)
        }
        Unary::Func(f) => match f {
            Func::Sin => x.sin(),
            Func::Cos => x.cos(),
            Func::Tan => x.tan(),
            Func::Asin => x.asin(),
            Func::Acos => x.acos(),
            Func::Atan => x.atan(),
            Func::Sinh => x.sinh(),
            Func::Cosh => x.cosh(),
            Func::Tanh => x.tanh(),
            Func::Exp => x.exp(),
            Func::Ln => x.ln(),
            Func::Log10 => x.log10(),
            Func::Log2 => x.log2(),
            Func::Sqrt => x.sqrt(),
            Func::Cbrt => x.cbrt(),
            Func::Abs => {
                if x.re < 0.0 {
                    -x
                } else {
                    x
                }
            }
        },
    }
}

#[inline]
fn apply_binary(b: Binary, x: D2, y: D2) -> D2 {
    match b {
        Binary::Add => x + y,
        Binary::Sub => x - y,
        Binary::Mul => x * y,
        Binary::Div => x / y,
        Binary::Pow => {
            if y.v1 == 0.0 && y.v2 == 0.0 {
                // Exponent stationary at this instant: the ln(x) terms vanish exactly, and this
                // form also handles x ≤ 0 with integer exponents.
                pow_const(x, y.re)
            } else {
                x.powd(y)
            }
        }
        Binary::Atan2 => x.atan2(y),
    }
}

/// `f(x)` by the chain rule from `f(x.re)`, `f'(x.re)`, `f''(x.re)`.
#[inline]
fn chain(x: D2, f0: f64, f1: f64, f2: f64) -> D2 {
    if x.v1 == 0.0 && x.v2 == 0.0 {
        // Constant argument: avoid 0·∞ from singular derivatives (e.g. 0^0.5).
        return D2::from_re(f0);
    }
    D2::new(f0, x.v1 * f1, x.v2 * f1 + x.v1 * x.v1 * f2)
}

/// `x^n` for a constant `n`, well defined at `x = 0` (`t^2.5`) and for `x < 0` with integer `n`.
#[inline]
fn pow_const(x: D2, n: f64) -> D2 {
    if n == 0.0 {
        return D2::from_re(1.0);
    }
    if n == 1.0 {
        return x;
    }
    if n == 2.0 {
        return x * x;
    }
    let r = x.re;
    if n.fract() == 0.0 && n.abs() <= 1024.0 {
        let k = n as i32;
        chain(
            x,
            r.powi(k),
            n * r.powi(k - 1),
            n * (n - 1.0) * r.powi(k - 2),
        )
    } else {
        chain(
            x,
            r.powf(n),
            n * r.powf(n - 1.0),
            n * (n - 1.0) * r.powf(n - 2.0),
        )
    }
}

// --- lexer ---

#[derive(Debug, Clone, Copy, PartialEq)]
enum Tok {
    Num(f64),
    Ident,
    Plus,
    Minus,
    Star,
    Slash,
    Caret,
    LParen,
    RParen,
    Comma,
    End,
}

#[derive(Debug, Clone, Copy)]
struct Token {
    kind: Tok,
    /// Byte offsets in the text.
    at: usize,
    end: usize,
}

fn column_of(text: &str, byte: usize) -> usize {
    text.get(..byte).map_or(0, |s| s.chars().count()) + 1
}

fn lex(text: &str) -> Result<Vec<Token>, ExprError> {
    let bytes = text.as_bytes();
    let mut tokens = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let c = bytes[i];
        let start = i;
        let kind = match c {
            b' ' | b'\t' | b'\n' | b'\r' => {
                i += 1;
                continue;
            }
            b'+' => Tok::Plus,
            b'-' => Tok::Minus,
            b'*' if bytes.get(i + 1) == Some(&b'*') => {
                i += 1;
                Tok::Caret
            }
            b'*' => Tok::Star,
            b'/' => Tok::Slash,
            b'^' => Tok::Caret,
            b'(' => Tok::LParen,
            b')' => Tok::RParen,
            b',' => Tok::Comma,
            b'0'..=b'9' | b'.' => {
                while i < bytes.len() && (bytes[i].is_ascii_digit() || bytes[i] == b'.') {
                    i += 1;
                }
                // Exponent: e or E, optional sign, at least one digit.
                if i < bytes.len() && (bytes[i] == b'e' || bytes[i] == b'E') {
                    let mut j = i + 1;
                    if j < bytes.len() && (bytes[j] == b'+' || bytes[j] == b'-') {
                        j += 1;
                    }
                    if j < bytes.len() && bytes[j].is_ascii_digit() {
                        while j < bytes.len() && bytes[j].is_ascii_digit() {
                            j += 1;
                        }
                        i = j;
                    }
                }
                let lexeme = &text[start..i];
                let value = lexeme
                    .parse::<f64>()
                    .map_err(|_| ExprError::InvalidNumber {
                        text: lexeme.to_string(),
                        column: column_of(text, start),
                    })?;
                tokens.push(Token {
                    kind: Tok::Num(value),
                    at: start,
                    end: i,
                });
                continue;
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || bytes[i] == b'_') {
                    i += 1;
                }
                tokens.push(Token {
                    kind: Tok::Ident,
                    at: start,
                    end: i,
                });
                continue;
            }
            _ => {
                let ch = text
                    .get(start..)
                    .and_then(|s| s.chars().next())
                    .unwrap_or('?');
                return Err(ExprError::UnexpectedChar {
                    ch,
                    column: column_of(text, start),
                });
            }
        };
        i += 1;
        tokens.push(Token {
            kind,
            at: start,
            end: i,
        });
    }
    tokens.push(Token {
        kind: Tok::End,
        at: text.len(),
        end: text.len(),
    });
    Ok(tokens)
}

// --- parser (recursive descent, emits postfix with constant folding) ---

enum Callee {
    Unary(Func),
    Binary(Binary),
}

fn lookup_function(name: &str) -> Option<Callee> {
    use Func::*;
    Some(Callee::Unary(match name {
        "sin" => Sin,
        "cos" => Cos,
        "tan" => Tan,
        "asin" => Asin,
        "acos" => Acos,
        "atan" => Atan,
        "sinh" => Sinh,
        "cosh" => Cosh,
        "tanh" => Tanh,
        "exp" => Exp,
        "ln" | "log" => Ln,
        "log10" => Log10,
        "log2" => Log2,
        "sqrt" => Sqrt,
        "cbrt" => Cbrt,
        "abs" => Abs,
        "atan2" => return Some(Callee::Binary(Binary::Atan2)),
        "pow" => return Some(Callee::Binary(Binary::Pow)),
        _ => return None,
    }))
}

fn lookup_constant(name: &str) -> Option<f64> {
    match name {
        "pi" => Some(PI),
        "tau" => Some(TAU),
        "e" => Some(E),
        _ => None,
    }
}

struct Parser<'a> {
    text: &'a str,
    tokens: Vec<Token>,
    pos: usize,
    out: Vec<Op>,
    depth: usize,
    open_parens: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Token {
        // The token list always ends with `End`, and `pos` never moves past it.
        self.tokens[self.pos.min(self.tokens.len() - 1)]
    }

    fn bump(&mut self) -> Token {
        let tok = self.peek();
        if tok.kind != Tok::End {
            self.pos += 1;
        }
        tok
    }

    fn column(&self, tok: Token) -> usize {
        column_of(self.text, tok.at)
    }

    fn unexpected(&self, expected: &'static str) -> ExprError {
        let tok = self.peek();
        let found = match tok.kind {
            Tok::End => "the end of the expression".to_string(),
            _ => format!("'{}'", self.text.get(tok.at..tok.end).unwrap_or("?")),
        };
        ExprError::Unexpected {
            expected,
            found,
            column: self.column(tok),
        }
    }

    fn enter(&mut self, tok: Token) -> Result<(), ExprError> {
        self.depth += 1;
        if self.depth > MAX_EXPR_DEPTH {
            return Err(ExprError::TooDeep {
                max: MAX_EXPR_DEPTH,
                column: self.column(tok),
            });
        }
        Ok(())
    }

    /// expr := term (('+' | '-') term)*
    fn expr(&mut self) -> Result<(), ExprError> {
        let start = self.out.len();
        self.term()?;
        loop {
            let op = match self.peek().kind {
                Tok::Plus => Binary::Add,
                Tok::Minus => Binary::Sub,
                _ => return Ok(()),
            };
            self.bump();
            let rhs = self.out.len();
            self.term()?;
            self.emit_binary(op, start, rhs);
        }
    }

    /// term := unary (('*' | '/') unary)*
    fn term(&mut self) -> Result<(), ExprError> {
        let start = self.out.len();
        self.unary()?;
        loop {
            let op = match self.peek().kind {
                Tok::Star => Binary::Mul,
                Tok::Slash => Binary::Div,
                _ => return Ok(()),
            };
            self.bump();
            let rhs = self.out.len();
            self.unary()?;
            self.emit_binary(op, start, rhs);
        }
    }

    /// unary := ('-' | '+') unary | power
    fn unary(&mut self) -> Result<(), ExprError> {
        let tok = self.peek();
        match tok.kind {
            Tok::Minus | Tok::Plus => {
                self.bump();
                self.enter(tok)?;
                let start = self.out.len();
                self.unary()?;
                self.depth -= 1;
                if tok.kind == Tok::Minus {
                    self.emit_unary(Unary::Neg, start);
                }
                Ok(())
            }
            _ => self.power(),
        }
    }

    /// power := primary (('^' | '**') unary)?   (right-associative through `unary`)
    fn power(&mut self) -> Result<(), ExprError> {
        let start = self.out.len();
        self.primary()?;
        let tok = self.peek();
        if tok.kind == Tok::Caret {
            self.bump();
            self.enter(tok)?;
            let rhs = self.out.len();
            self.unary()?;
            self.depth -= 1;
            self.emit_binary(Binary::Pow, start, rhs);
        }
        Ok(())
    }

    /// primary := number | 't' | constant | function '(' args ')' | '(' expr ')'
    fn primary(&mut self) -> Result<(), ExprError> {
        let tok = self.peek();
        match tok.kind {
            Tok::Num(v) => {
                self.bump();
                self.out.push(Op::Push(Leaf::Const(v)));
                Ok(())
            }
            Tok::Ident => {
                self.bump();
                let name = self.text.get(tok.at..tok.end).unwrap_or("");
                let called = self.peek().kind == Tok::LParen;
                if name == "t" {
                    self.out.push(Op::Push(Leaf::T));
                    return Ok(());
                }
                if let Some(c) = lookup_constant(name) {
                    self.out.push(Op::Push(Leaf::Const(c)));
                    return Ok(());
                }
                let column = self.column(tok);
                match (lookup_function(name), called) {
                    (Some(callee), true) => self.call(tok, name, callee),
                    (Some(_), false) => Err(ExprError::MissingCall {
                        name: name.to_string(),
                        column,
                    }),
                    (None, true) => Err(ExprError::UnknownFunction {
                        name: name.to_string(),
                        column,
                    }),
                    (None, false) => Err(ExprError::UnknownVariable {
                        name: name.to_string(),
                        column,
                    }),
                }
            }
            Tok::LParen => {
                self.bump();
                self.enter(tok)?;
                self.open_parens += 1;
                self.expr()?;
                self.close(tok, "an operator or ')'")?;
                self.open_parens -= 1;
                self.depth -= 1;
                Ok(())
            }
            Tok::RParen if self.open_parens == 0 => Err(ExprError::UnmatchedParen {
                column: self.column(tok),
            }),
            _ => Err(self.unexpected("a number, 't', a function or '('")),
        }
    }

    /// Expect the `)` matching `open`.
    fn close(&mut self, open: Token, expected: &'static str) -> Result<(), ExprError> {
        match self.peek().kind {
            Tok::RParen => {
                self.bump();
                Ok(())
            }
            Tok::End => Err(ExprError::UnclosedParen {
                column: self.column(open),
            }),
            _ => Err(self.unexpected(expected)),
        }
    }

    fn call(&mut self, name_tok: Token, name: &str, callee: Callee) -> Result<(), ExprError> {
        let open = self.bump(); // '('
        self.enter(open)?;
        self.open_parens += 1;
        let mut starts = Vec::with_capacity(2);
        if self.peek().kind != Tok::RParen {
            loop {
                starts.push(self.out.len());
                self.expr()?;
                if self.peek().kind == Tok::Comma {
                    self.bump();
                } else {
                    break;
                }
            }
        }
        self.close(open, "an operator, ',' or ')'")?;
        self.open_parens -= 1;
        self.depth -= 1;
        let expected = match callee {
            Callee::Unary(_) => 1,
            Callee::Binary(_) => 2,
        };
        if starts.len() != expected {
            return Err(ExprError::Arity {
                name: name.to_string(),
                column: self.column(name_tok),
                expected,
                found: starts.len(),
            });
        }
        match callee {
            Callee::Unary(f) => self.emit_unary(Unary::Func(f), starts[0]),
            Callee::Binary(b) => self.emit_binary(b, starts[0], starts[1]),
        }
        Ok(())
    }

    /// The constant that the code from `start` to the end of the output computes, if any.
    fn constant_from(&self, start: usize) -> Option<f64> {
        match self.out.get(start..) {
            Some([Op::Push(Leaf::Const(c))]) => Some(*c),
            _ => None,
        }
    }

    /// Emit `u` applied to the operand compiled from `start`, folding constants.
    fn emit_unary(&mut self, u: Unary, start: usize) {
        if let Some(c) = self.constant_from(start) {
            self.out.truncate(start);
            let v = apply_unary(u, D2::from_re(c)).re;
            self.out.push(Op::Push(Leaf::Const(v)));
        } else {
            self.out.push(Op::Unary(u));
        }
    }

    /// Emit `b` on operands compiled from `lhs..rhs` and `rhs..`, folding constants and using
    /// the constant-operand forms.
    fn emit_binary(&mut self, b: Binary, lhs: usize, rhs: usize) {
        let left = if rhs == lhs + 1 {
            match self.out.get(lhs) {
                Some(Op::Push(Leaf::Const(c))) => Some(*c),
                _ => None,
            }
        } else {
            None
        };
        let right = self.constant_from(rhs);
        match (left, right) {
            (Some(a), Some(c)) => {
                self.out.truncate(lhs);
                let v = apply_binary(b, D2::from_re(a), D2::from_re(c)).re;
                self.out.push(Op::Push(Leaf::Const(v)));
            }
            (_, Some(c)) if b != Binary::Atan2 => {
                self.out.truncate(rhs);
                self.out.push(Op::Unary(match b {
                    Binary::Add => Unary::AddC(c),
                    Binary::Sub => Unary::AddC(-c),
                    Binary::Mul => Unary::MulC(c),
                    Binary::Div => Unary::DivC(c),
                    _ => Unary::PowC(c),
                }));
            }
            (Some(a), _) if b != Binary::Atan2 => {
                self.out.remove(lhs);
                self.out.push(Op::Unary(match b {
                    Binary::Add => Unary::AddC(a),
                    Binary::Sub => Unary::CSub(a),
                    Binary::Mul => Unary::MulC(a),
                    Binary::Div => Unary::CDiv(a),
                    _ => Unary::CPow(a),
                }));
            }
            _ => self.out.push(Op::Binary(b)),
        }
    }
}

// ------------------------------------------------------------------------------------------------
// Sample laws
// ------------------------------------------------------------------------------------------------

/// A law given by timestamped samples through a natural cubic spline; built by
/// [`TargetLaw::from_csv_str`] or [`TargetLaw::from_csv_file`].
#[derive(Debug, Clone)]
pub struct SampleLaw {
    knots: Vec<f64>,
    position: [Spline; 3],
    /// Unwrapped roll, pitch, yaw.
    rpy: Option<[Spline; 3]>,
}

impl SampleLaw {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.knots.len()
    }

    /// Always false (a law has at least [`MIN_SAMPLES`] samples).
    pub fn is_empty(&self) -> bool {
        self.knots.is_empty()
    }

    /// `[t_first, t_last]` `[s]`.
    pub fn time_range(&self) -> (f64, f64) {
        (
            self.knots.first().copied().unwrap_or(0.0),
            self.knots.last().copied().unwrap_or(0.0),
        )
    }

    fn sample(&self, t: f64) -> TargetState {
        let (t0, t1) = self.time_range();
        let at = if t < t0 {
            Locate::Before
        } else if t > t1 {
            Locate::After
        } else {
            // Also reached by NaN, which then propagates through τ.
            let i = self.knots.partition_point(|&k| k <= t).saturating_sub(1);
            let i = i.min(self.knots.len().saturating_sub(2));
            Locate::In(i, t - self.knots[i])
        };
        let [x, y, z] = [0, 1, 2].map(|c| self.position[c].eval(at));
        let mut state = TargetState {
            position: Vector3::new(x.value, y.value, z.value),
            velocity: Vector3::new(x.first, y.first, z.first),
            acceleration: Vector3::new(x.second, y.second, z.second),
            ..TargetState::at_rest(Vector3::zeros())
        };
        if let Some(rpy) = &self.rpy {
            let (r, w, dw) = rotation_from_rpy(rpy[0].eval(at), rpy[1].eval(at), rpy[2].eval(at));
            state.orientation = r;
            state.angular_velocity = w;
            state.angular_acceleration = dw;
        }
        state
    }
}

#[derive(Debug, Clone, Copy)]
enum Locate {
    Before,
    After,
    /// Segment index and `τ = t − t_i`.
    In(usize, f64),
}

/// Natural cubic spline of one coordinate: on segment i, `s(τ) = a + bτ + cτ² + dτ³`,
/// `τ = t − t_i`.
#[derive(Debug, Clone)]
struct Spline {
    segments: Vec<[f64; 4]>,
    first: f64,
    last: f64,
}

impl Spline {
    /// Natural cubic spline through `(t_i, y_i)`; `t` strictly increasing, `len ≥ 2`
    /// (guaranteed by the caller). Second derivatives `M_i` from the tridiagonal system
    /// `h_{i−1} M_{i−1} + 2(h_{i−1} + h_i) M_i + h_i M_{i+1} = 6(Δ_i − Δ_{i−1})`,
    /// `Δ_i = (y_{i+1} − y_i)/h_i`, `M_0 = M_n = 0`, solved by the Thomas algorithm.
    fn natural(t: &[f64], y: &[f64]) -> Spline {
        let n = t.len().min(y.len());
        let segments = if n < 2 {
            Vec::new()
        } else {
            let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
            let slope: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
            let mut m = vec![0.0; n];
            // Forward sweep over the interior unknowns M_1..M_{n−2}.
            let mut c_prime = vec![0.0; n];
            let mut d_prime = vec![0.0; n];
            for i in 1..n - 1 {
                let a = h[i - 1];
                let b = 2.0 * (h[i - 1] + h[i]);
                let c = h[i];
                let d = 6.0 * (slope[i] - slope[i - 1]);
                let denom = b - a * c_prime[i - 1];
                c_prime[i] = c / denom;
                d_prime[i] = (d - a * d_prime[i - 1]) / denom;
            }
            for i in (1..n - 1).rev() {
                m[i] = d_prime[i] - c_prime[i] * m[i + 1];
            }
            (0..n - 1)
                .map(|i| {
                    [
                        y[i],
                        slope[i] - h[i] * (2.0 * m[i] + m[i + 1]) / 6.0,
                        m[i] / 2.0,
                        (m[i + 1] - m[i]) / (6.0 * h[i]),
                    ]
                })
                .collect()
        };
        Spline {
            segments,
            first: y.first().copied().unwrap_or(0.0),
            last: y.get(n.wrapping_sub(1)).copied().unwrap_or(0.0),
        }
    }

    fn eval(&self, at: Locate) -> Jet {
        let rest = |value| Jet {
            value,
            first: 0.0,
            second: 0.0,
        };
        match at {
            Locate::Before => rest(self.first),
            Locate::After => rest(self.last),
            Locate::In(i, tau) => match self.segments.get(i) {
                Some(&[a, b, c, d]) => Jet {
                    value: a + tau * (b + tau * (c + tau * d)),
                    first: b + tau * (2.0 * c + tau * 3.0 * d),
                    second: 2.0 * c + tau * 6.0 * d,
                },
                None => rest(f64::NAN),
            },
        }
    }
}

/// Add multiples of 2π so that consecutive angles differ by at most π.
fn unwrap_angles(angles: &mut [f64]) {
    for i in 1..angles.len() {
        let d = angles[i] - angles[i - 1];
        angles[i] -= TAU * (d / TAU).round();
    }
}

/// 1-based line numbers of CSV records from the byte offsets where the reader started them
/// (skipping the line ends, blank lines and `#` comment lines the reader passed over first).
/// Offsets must be non-decreasing; counting is incremental (linear in the file).
struct LineCounter<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: usize,
}

impl<'a> LineCounter<'a> {
    fn new(text: &'a str) -> LineCounter<'a> {
        LineCounter {
            bytes: text.as_bytes(),
            pos: 0,
            line: 1,
        }
    }

    fn line_at(&mut self, byte: usize) -> usize {
        let b = self.bytes;
        let mut p = byte.clamp(self.pos, b.len());
        loop {
            while p < b.len() && (b[p] == b'\n' || b[p] == b'\r') {
                p += 1;
            }
            let line_start = p == 0 || b[p - 1] == b'\n' || b[p - 1] == b'\r';
            if p < b.len() && b[p] == b'#' && line_start {
                while p < b.len() && b[p] != b'\n' {
                    p += 1;
                }
                continue;
            }
            break;
        }
        self.line += b[self.pos..p].iter().filter(|&&c| c == b'\n').count();
        self.pos = p;
        self.line
    }

    fn record_line(&mut self, record: &csv::StringRecord) -> usize {
        self.line_at(record.position().map_or(0, |p| p.byte() as usize))
    }
}

const COLUMNS: [&str; 7] = ["t", "x", "y", "z", "roll", "pitch", "yaw"];

fn parse_csv(text: &str) -> Result<SampleLaw, (usize, CsvProblem)> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    // The reader's own line numbers drift over blank lines, comments and CRLF; lines are
    // counted here from the byte offset where it started reading a record.
    let mut lines = LineCounter::new(text);
    let malformed = |e: csv::Error, lines: &mut LineCounter| {
        let line = e.position().map_or(1, |p| lines.line_at(p.byte() as usize));
        (
            line,
            CsvProblem::Malformed {
                message: e.to_string(),
            },
        )
    };
    let blank = |r: &csv::StringRecord| r.iter().all(|f| f.is_empty());

    let mut records = reader.records();
    // Header.
    let header = loop {
        match records.next() {
            None => return Err((1, CsvProblem::Empty)),
            Some(r) => {
                let r = r.map_err(|e| malformed(e, &mut lines))?;
                if !blank(&r) {
                    break r;
                }
            }
        }
    };
    let header_line = lines.record_line(&header);
    // index[k] = field index of COLUMNS[k].
    let mut index: [Option<usize>; 7] = [None; 7];
    for (field, name) in header.iter().enumerate() {
        let lower = name.to_ascii_lowercase();
        match COLUMNS.iter().position(|c| *c == lower) {
            Some(k) if index[k].is_some() => {
                return Err((
                    header_line,
                    CsvProblem::DuplicateColumn {
                        column: name.to_string(),
                    },
                ))
            }
            Some(k) => index[k] = Some(field),
            None => {
                return Err((
                    header_line,
                    CsvProblem::UnknownColumn {
                        column: name.to_string(),
                    },
                ))
            }
        }
    }
    let has_rpy = index[4..].iter().any(Option::is_some);
    let wanted = if has_rpy { 7 } else { 4 };
    let mut fields = [0usize; 7];
    for k in 0..wanted {
        fields[k] = index[k].ok_or((
            header_line,
            CsvProblem::MissingColumn { column: COLUMNS[k] },
        ))?;
    }

    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); wanted];
    let mut row_lines: Vec<usize> = Vec::new();
    let mut last_line = header_line;
    for record in records {
        let record = record.map_err(|e| malformed(e, &mut lines))?;
        if blank(&record) {
            continue;
        }
        let line = lines.record_line(&record);
        last_line = line;
        if record.len() != header.len() {
            return Err((
                line,
                CsvProblem::FieldCount {
                    expected: header.len(),
                    found: record.len(),
                },
            ));
        }
        for k in 0..wanted {
            let raw = record.get(fields[k]).unwrap_or("");
            let value: f64 = raw.parse().map_err(|_| {
                (
                    line,
                    CsvProblem::NonNumeric {
                        column: COLUMNS[k],
                        value: raw.to_string(),
                    },
                )
            })?;
            if !value.is_finite() {
                return Err((
                    line,
                    CsvProblem::NonFinite {
                        column: COLUMNS[k],
                        value: raw.to_string(),
                    },
                ));
            }
            let limit = match k {
                0 => MAX_SAMPLE_TIME,
                1..=3 => MAX_SAMPLE_POSITION,
                _ => MAX_SAMPLE_ANGLE,
            };
            if value.abs() > limit {
                return Err((
                    line,
                    CsvProblem::OutOfRange {
                        column: COLUMNS[k],
                        value,
                        limit,
                    },
                ));
            }
            if k == 0 {
                if let Some(&previous) = columns[0].last() {
                    if value <= previous {
                        return Err((
                            line,
                            CsvProblem::TimeNotIncreasing {
                                previous,
                                time: value,
                            },
                        ));
                    }
                    if value - previous < MIN_SAMPLE_SPACING {
                        return Err((
                            line,
                            CsvProblem::TooClose {
                                previous,
                                time: value,
                                spacing: value - previous,
                                min: MIN_SAMPLE_SPACING,
                            },
                        ));
                    }
                }
                row_lines.push(line);
            }
            columns[k].push(value);
        }
    }
    let rows = columns[0].len();
    if rows < MIN_SAMPLES {
        return Err((
            last_line,
            CsvProblem::TooFewRows {
                rows,
                min: MIN_SAMPLES,
            },
        ));
    }
    let knots = std::mem::take(&mut columns[0]);
    let spline = |y: &[f64]| Spline::natural(&knots, y);
    let position = [
        spline(&columns[1]),
        spline(&columns[2]),
        spline(&columns[3]),
    ];
    let rpy = if has_rpy {
        for angles in &mut columns[4..] {
            unwrap_angles(angles);
        }
        Some([
            spline(&columns[4]),
            spline(&columns[5]),
            spline(&columns[6]),
        ])
    } else {
        None
    };
    // The derivatives at every sample within physical bounds.
    let [v_max, a_max, w_max, dw_max] = MAX_SAMPLE_DERIVATIVES;
    const NAMES: [[&str; 2]; 6] = [
        ["velocity of x, m/s", "acceleration of x, m/s²"],
        ["velocity of y, m/s", "acceleration of y, m/s²"],
        ["velocity of z, m/s", "acceleration of z, m/s²"],
        ["rate of roll, rad/s", "acceleration of roll, rad/s²"],
        ["rate of pitch, rad/s", "acceleration of pitch, rad/s²"],
        ["rate of yaw, rad/s", "acceleration of yaw, rad/s²"],
    ];
    let splines = position.iter().chain(rpy.iter().flatten());
    for (c, sp) in splines.enumerate() {
        let (l1, l2) = if c < 3 {
            (v_max, a_max)
        } else {
            (w_max, dw_max)
        };
        for (i, seg) in sp.segments.iter().enumerate() {
            // At the segment's start and end (the last sample's end derivatives too).
            let h = knots[i + 1] - knots[i];
            let [_, b, c2, d] = *seg;
            for (row, first, second) in [
                (i, b, 2.0 * c2),
                (
                    i + 1,
                    b + h * (2.0 * c2 + 3.0 * d * h),
                    2.0 * c2 + 6.0 * d * h,
                ),
            ] {
                let line = row_lines.get(row).copied().unwrap_or(last_line);
                for (what, value, limit) in [(NAMES[c][0], first, l1), (NAMES[c][1], second, l2)] {
                    if value.is_nan() || value.abs() > limit {
                        return Err((line, CsvProblem::Derivative { what, value, limit }));
                    }
                }
            }
        }
    }
    Ok(SampleLaw {
        knots,
        position,
        rpy,
    })
}

// ------------------------------------------------------------------------------------------------
// Tests
// ------------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use pursuit_core::math::so3_log;

    const PAPER: [&str; 3] = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"];

    fn jet(text: &str, t: f64) -> Jet {
        match Expression::parse(text) {
            Ok(e) => e.eval(t),
            Err(err) => panic!("{text}: {err}"),
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + b.abs())
    }

    fn check(text: &str, f: impl Fn(f64) -> [f64; 3], ts: &[f64]) {
        for &t in ts {
            let j = jet(text, t);
            let want = f(t);
            let got = [j.value, j.first, j.second];
            for k in 0..3 {
                assert!(
                    close(got[k], want[k], 1e-12),
                    "{text} at t = {t}: derivative {k}: got {} want {}",
                    got[k],
                    want[k]
                );
            }
        }
    }

    fn law(position: [&str; 3], rpy: Option<[&str; 3]>) -> TargetLaw {
        match TargetLaw::from_expressions(&position, rpy.as_ref()) {
            Ok(l) => l,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn paper_law_exact_derivatives() {
        let l = law(PAPER, None);
        assert!(!l.has_orientation());
        for i in 0..=60 {
            let t = i as f64 * 0.1;
            let s = l.sample(t);
            let p = Vector3::new(0.25 * (0.5 * t).sin() + 1.25, -0.3 * t + 1.5, 0.3);
            let v = Vector3::new(0.125 * (0.5 * t).cos(), -0.3, 0.0);
            let a = Vector3::new(-0.0625 * (0.5 * t).sin(), 0.0, 0.0);
            assert!((s.position - p).norm() < 1e-12);
            assert!((s.velocity - v).norm() < 1e-12);
            assert!((s.acceleration - a).norm() < 1e-12);
            assert_eq!(s.orientation, Rotation3::identity());
            assert_eq!(s.angular_velocity, Vector3::zeros());
        }
    }

    #[test]
    fn derivatives_match_closed_forms() {
        let ts = [0.3, 0.7, 1.1, 2.5];
        check("t^3", |t| [t.powi(3), 3.0 * t * t, 6.0 * t], &ts);
        check(
            "t**2.5",
            |t| [t.powf(2.5), 2.5 * t.powf(1.5), 3.75 * t.sqrt()],
            &ts,
        );
        check(
            "exp(-2*t)*cos(3*t)",
            |t| {
                let (e, c, s) = ((-2.0 * t).exp(), (3.0 * t).cos(), (3.0 * t).sin());
                [e * c, e * (-2.0 * c - 3.0 * s), e * (-5.0 * c + 12.0 * s)]
            },
            &ts,
        );
        check(
            "sqrt(1 + t^2)",
            |t| {
                let r = (1.0 + t * t).sqrt();
                [r, t / r, 1.0 / (r * r * r)]
            },
            &ts,
        );
        check(
            "ln(1+t)",
            |t| {
                [
                    (1.0 + t).ln(),
                    1.0 / (1.0 + t),
                    -1.0 / ((1.0 + t) * (1.0 + t)),
                ]
            },
            &ts,
        );
        check(
            "tanh(t)",
            |t| {
                let th = t.tanh();
                [th, 1.0 - th * th, -2.0 * th * (1.0 - th * th)]
            },
            &ts,
        );
        check(
            "2^t",
            |t| {
                let l = 2f64.ln();
                [2f64.powf(t), 2f64.powf(t) * l, 2f64.powf(t) * l * l]
            },
            &ts,
        );
        check(
            "atan2(sin(t), cos(t)) + atan(t) - asin(0.3*t) + acos(0.2*t)",
            |t| {
                let u = 0.3 * t;
                let w = 0.2 * t;
                let ru = (1.0 - u * u).sqrt();
                let rw = (1.0 - w * w).sqrt();
                [
                    t + t.atan() - u.asin() + w.acos(),
                    1.0 + 1.0 / (1.0 + t * t) - 0.3 / ru - 0.2 / rw,
                    -2.0 * t / ((1.0 + t * t) * (1.0 + t * t))
                        - 0.09 * u / (ru * ru * ru)
                        - 0.04 * w / (rw * rw * rw),
                ]
            },
            &ts,
        );
        check(
            "abs(t - 1)",
            |t| {
                let s = (t - 1.0).signum();
                [(t - 1.0).abs(), s, 0.0]
            },
            &ts,
        );
        check(
            "1/t + pow(t, 3) - 4/t^2",
            |t| {
                [
                    1.0 / t + t.powi(3) - 4.0 / (t * t),
                    -1.0 / (t * t) + 3.0 * t * t + 8.0 / t.powi(3),
                    2.0 / t.powi(3) + 6.0 * t - 24.0 / t.powi(4),
                ]
            },
            &ts,
        );
        check(
            "t^t",
            |t| {
                let f = t.powf(t);
                let g = t.ln() + 1.0;
                [f, f * g, f * (g * g + 1.0 / t)]
            },
            &ts,
        );
        check(
            "sinh(t)*cosh(t) - tan(t) + log10(t) + log2(t) + cbrt(t)",
            |t| {
                let c = t.cos();
                let ln10 = 10f64.ln();
                let ln2 = 2f64.ln();
                [
                    t.sinh() * t.cosh() - t.tan() + t.log10() + t.log2() + t.cbrt(),
                    (2.0 * t).cosh() - 1.0 / (c * c)
                        + 1.0 / (t * ln10)
                        + 1.0 / (t * ln2)
                        + t.powf(-2.0 / 3.0) / 3.0,
                    2.0 * (2.0 * t).sinh()
                        - 2.0 * t.tan() / (c * c)
                        - 1.0 / (t * t * ln10)
                        - 1.0 / (t * t * ln2)
                        - 2.0 / 9.0 * t.powf(-5.0 / 3.0),
                ]
            },
            &ts,
        );
        // Powers at zero and of negative bases with integer exponents.
        check(
            "t^2.5",
            |t| [t.powf(2.5), 2.5 * t.powf(1.5), 3.75 * t.sqrt()],
            &[0.0],
        );
        check(
            "(t-2)^3",
            |t| [(t - 2.0).powi(3), 3.0 * (t - 2.0).powi(2), 6.0 * (t - 2.0)],
            &ts,
        );
    }

    #[test]
    fn syntax_and_precedence() {
        let value = |s: &str| jet(s, 2.0).value;
        assert_eq!(value("-2^2"), -4.0);
        assert_eq!(value("-t^2"), -4.0);
        assert_eq!(value("2^3^2"), 512.0);
        assert_eq!(value("2^-1"), 0.5);
        assert_eq!(value("3 - 2 - 1"), 0.0);
        assert_eq!(value("8 / 4 / 2"), 1.0);
        assert_eq!(value("1e-3 * t + .5 + 2E1"), 20.502);
        assert_eq!(value("+t * -t"), -4.0);
        assert_eq!(value("((t))"), 2.0);
        assert_eq!(value("pi"), PI);
        assert_eq!(value("tau / 2 - pi"), 0.0);
        assert_eq!(value("e"), E);
        assert_eq!(value("t - 1 - 1"), 0.0);
        assert_eq!(value("2 * t * 3"), 12.0);
        assert!(Expression::parse("0.3").is_ok_and(|e| e.is_constant()));
        assert!(Expression::parse("sin(pi/2) * 2^3").is_ok_and(|e| e.is_constant()));
        assert!(Expression::parse("0*t").is_ok_and(|e| !e.is_constant()));
        // A deep but legal expression evaluates on the large stack.
        let deep = format!("{}t{}", "(t+".repeat(20), ")".repeat(20));
        assert_eq!(jet(&deep, 1.0).value, 21.0);
        assert_eq!(jet(&deep, 1.0).first, 21.0);
    }

    #[test]
    fn expression_errors() {
        let err = |s: &str| match Expression::parse(s) {
            Ok(_) => panic!("{s:?} parsed"),
            Err(e) => e,
        };
        assert_eq!(
            err("-0.3*x + 1.5"),
            ExprError::UnknownVariable {
                name: "x".into(),
                column: 6
            }
        );
        assert_eq!(err("sin(t"), ExprError::UnclosedParen { column: 4 });
        assert_eq!(err("(1 + sin(t)"), ExprError::UnclosedParen { column: 1 });
        assert_eq!(err("t)"), ExprError::UnmatchedParen { column: 2 });
        assert_eq!(err(")"), ExprError::UnmatchedParen { column: 1 });
        assert_eq!(err(""), ExprError::Empty);
        assert_eq!(err("   "), ExprError::Empty);
        assert!(matches!(err("2t"), ExprError::Unexpected { column: 2, .. }));
        assert!(matches!(
            err("t +"),
            ExprError::Unexpected { column: 4, .. }
        ));
        assert!(matches!(
            err("3 + * 4"),
            ExprError::Unexpected { column: 5, .. }
        ));
        assert!(matches!(err("()"), ExprError::Unexpected { column: 2, .. }));
        assert!(matches!(
            err("foo(t)"),
            ExprError::UnknownFunction { column: 1, .. }
        ));
        assert!(matches!(
            err("sin t"),
            ExprError::MissingCall { column: 1, .. }
        ));
        assert!(matches!(
            err("atan2(t)"),
            ExprError::Arity {
                expected: 2,
                found: 1,
                ..
            }
        ));
        assert!(matches!(err("sin()"), ExprError::Arity { found: 0, .. }));
        assert!(matches!(
            err("1..2"),
            ExprError::InvalidNumber { column: 1, .. }
        ));
        assert!(matches!(
            err("t $ 2"),
            ExprError::UnexpectedChar { ch: '$', column: 3 }
        ));
        assert!(matches!(
            err("π*t"),
            ExprError::UnexpectedChar {
                ch: 'π', column: 1
            }
        ));
        assert!(matches!(
            err("2*π"),
            ExprError::UnexpectedChar {
                ch: 'π', column: 3
            }
        ));
        let deep = format!("{}t{}", "(".repeat(100), ")".repeat(100));
        assert!(matches!(err(&deep), ExprError::TooDeep { .. }));
        let long_chain = "-".repeat(100_000) + "t";
        assert!(matches!(err(&long_chain), ExprError::TooDeep { .. }));
        // Messages name what is wrong.
        assert_eq!(
            err("t*y").to_string(),
            "unknown variable 'y' at column 3 (the only variable is 't')"
        );
        assert_eq!(
            err("2t").to_string(),
            "expected an operator or the end of the expression at column 2, found 't'"
        );
    }

    #[test]
    fn law_errors_name_the_component() {
        let e = TargetLaw::from_expressions(&["t", "-0.3*x", "0"], None).unwrap_err();
        assert!(matches!(
            e,
            TargetLawError::Expression {
                component: Component::Position(1),
                ..
            }
        ));
        assert_eq!(
            e.to_string(),
            "position[1] = \"-0.3*x\": unknown variable 'x' at column 6 (the only variable is 't')"
        );
        let e =
            TargetLaw::from_expressions(&["t", "t", "t"], Some(&["0", "0", "sin(t"])).unwrap_err();
        assert!(e
            .to_string()
            .starts_with("rpy[2] = \"sin(t\": unbalanced parenthesis"));
    }

    #[test]
    fn long_chains_do_not_overflow() {
        // Left-associative chains are flat: no recursion in evaluation or drop.
        let text = vec!["t"; 20_000].join(" + ");
        let j = jet(&text, 1.5);
        assert_eq!(j.value, 30_000.0);
        assert_eq!(j.first, 20_000.0);
        // Many pending operands at once are rejected, not overflowed.
        let nested = "t + t * atan2(t, ".repeat(50) + "t" + &")".repeat(50);
        assert!(matches!(
            Expression::parse(&nested),
            Err(ExprError::TooComplex { .. })
        ));
    }

    #[test]
    fn rotation_matches_urdf_rpy() {
        for &(r, p, y) in &[(0.3, -0.4, 1.2), (-2.0, 1.2, 3.0), (0.0, 0.0, 0.0)] {
            let j = |v| Jet {
                value: v,
                first: 0.0,
                second: 0.0,
            };
            let (rot, w, dw) = rotation_from_rpy(j(r), j(p), j(y));
            let want = Rotation3::from_euler_angles(r, p, y);
            assert!((rot.matrix() - want.matrix()).norm() < 1e-15);
            assert_eq!(w, Vector3::zeros());
            assert_eq!(dw, Vector3::zeros());
        }
    }

    #[test]
    fn angular_velocity_and_acceleration_match_finite_differences() {
        let rpy = [
            "0.4*sin(1.3*t) + 0.1",
            "0.5*cos(0.7*t) - 0.2*t",
            "1.5*t - 0.3*t^2",
        ];
        let l = law(PAPER, Some(rpy));
        assert!(l.has_orientation());
        let h = 1e-5;
        for i in 0..20 {
            let t = 0.37 * i as f64;
            let s = l.sample(t);
            let (a, b) = (l.sample(t + h), l.sample(t - h));
            let w_fd = so3_log(&(a.orientation * b.orientation.inverse())) / (2.0 * h);
            assert!(
                (s.angular_velocity - w_fd).norm() < 1e-6,
                "t = {t}: ω {} vs FD {}",
                s.angular_velocity,
                w_fd
            );
            let dw_fd = (a.angular_velocity - b.angular_velocity) / (2.0 * h);
            assert!(
                (s.angular_acceleration - dw_fd).norm() < 1e-6,
                "t = {t}: ω̇ {} vs FD {}",
                s.angular_acceleration,
                dw_fd
            );
            // Orientation is the rpy rotation.
            let want = Rotation3::from_euler_angles(
                0.4 * (1.3 * t).sin() + 0.1,
                0.5 * (0.7 * t).cos() - 0.2 * t,
                1.5 * t - 0.3 * t * t,
            );
            assert!((s.orientation.matrix() - want.matrix()).norm() < 1e-12);
        }
    }

    #[test]
    fn fixed_law() {
        let p = Vector3::new(1.0, 2.0, 3.0);
        let l = TargetLaw::fixed(p, None);
        assert!(!l.has_orientation());
        assert_eq!(l.sample(5.0), TargetState::at_rest(p));
        let r = Rotation3::from_euler_angles(0.1, 0.2, 0.3);
        let l = TargetLaw::fixed(p, Some(r));
        assert!(l.has_orientation());
        assert_eq!(l.sample(-1.0).orientation, r);
        assert_eq!(l.time_range(), None);
    }

    #[test]
    fn non_finite_is_reported_not_panicking() {
        let l = law(["ln(t)", "1/t", "sqrt(t)"], None);
        assert!(!l.sample(0.0).is_finite());
        assert!(l.sample(1.0).is_finite());
        assert!(!l.sample(f64::NAN).is_finite());
    }

    // --- spline and CSV ---

    fn csv_of(f: impl Fn(f64) -> [f64; 3], t0: f64, dt: f64, n: usize) -> String {
        let mut s = String::from("t,x,y,z\n");
        for i in 0..n {
            let t = t0 + dt * i as f64;
            let p = f(t);
            s += &format!("{t},{},{},{}\n", p[0], p[1], p[2]);
        }
        s
    }

    fn samples(text: &str) -> TargetLaw {
        match TargetLaw::from_csv_str(text, "test.csv") {
            Ok(l) => l,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn spline_reproduces_cubic_in_the_interior() {
        let f = |t: f64| [t * t * t - 2.0 * t * t + 0.5 * t + 1.0, 2.0 * t - 1.0, 0.0];
        let df = |t: f64| [3.0 * t * t - 4.0 * t + 0.5, 2.0, 0.0];
        let ddf = |t: f64| [6.0 * t - 4.0, 0.0, 0.0];
        // Irregular knots: 0, 0.05, ... with a wobble.
        let n = 81;
        let mut text = String::from("t,x,y,z\n");
        let mut knots = Vec::new();
        for i in 0..n {
            let t = 0.05 * i as f64 + 0.01 * ((i * 7 % 5) as f64 - 2.0) * 0.2;
            knots.push(t);
            let p = f(t);
            text += &format!("{t:.17},{:.17},{:.17},{:.17}\n", p[0], p[1], p[2]);
        }
        let l = samples(&text);
        assert_eq!(l.time_range(), Some((knots[0], knots[n - 1])));
        // Samples are reproduced at every knot.
        for &t in &knots {
            let s = l.sample(t);
            assert!((s.position.x - f(t)[0]).abs() < 1e-12, "t = {t}");
            // A straight line is reproduced with its derivatives everywhere.
            assert!((s.velocity.y - 2.0).abs() < 1e-9);
            assert!(s.acceleration.y.abs() < 1e-8);
        }
        // Interior, 20+ knots from the ends: the natural end conditions' error has decayed.
        for i in 0..200 {
            let t = knots[20] + (knots[n - 21] - knots[20]) * i as f64 / 199.0;
            let s = l.sample(t);
            assert!((s.position.x - f(t)[0]).abs() < 1e-12, "t = {t}");
            assert!(
                (s.velocity.x - df(t)[0]).abs() < 1e-9,
                "t = {t}: {} vs {}",
                s.velocity.x,
                df(t)[0]
            );
            assert!((s.acceleration.x - ddf(t)[0]).abs() < 1e-8, "t = {t}");
        }
        // Natural end conditions: zero second derivative at the first and last sample.
        assert!(l.sample(knots[0]).acceleration.x.abs() < 1e-12);
        assert!(l.sample(knots[n - 1]).acceleration.x.abs() < 1e-9);
    }

    #[test]
    fn spline_is_c2_and_matches_the_paper_law() {
        let paper = law(PAPER, None);
        let text = csv_of(|t| paper.sample(t).position.into(), 0.0, 0.01, 601);
        let l = samples(&text);
        assert!(!l.has_orientation());
        for i in 0..500 {
            let t = 0.5 + 5.0 * i as f64 / 500.0 + 1e-3;
            let (s, want) = (l.sample(t), paper.sample(t));
            assert!((s.position - want.position).norm() < 1e-9);
            assert!((s.velocity - want.velocity).norm() < 1e-7);
            assert!((s.acceleration - want.acceleration).norm() < 1e-4);
        }
        // Continuity of position, velocity and acceleration across a knot.
        let (a, b) = (l.sample(3.0 - 1e-9), l.sample(3.0 + 1e-9));
        assert!((a.position - b.position).norm() < 1e-9);
        assert!((a.velocity - b.velocity).norm() < 1e-8);
        assert!((a.acceleration - b.acceleration).norm() < 1e-6);
        // Outside the range: the end samples at rest.
        let before = l.sample(-1.0);
        assert_eq!(before.position, Vector3::new(1.25, 1.5, 0.3));
        assert_eq!(before.velocity, Vector3::zeros());
        assert_eq!(before.acceleration, Vector3::zeros());
        let after = l.sample(100.0);
        assert!((after.position - paper.sample(6.0).position).norm() < 1e-12);
        assert_eq!(after.velocity, Vector3::zeros());
        // At the first sample the spline (not the hold) applies.
        assert!(l.sample(0.0).velocity.norm() > 0.1);
        assert!(!l.sample(f64::NAN).is_finite());
    }

    #[test]
    fn csv_orientation_unwraps_angles() {
        // Yaw turns at 1 rad/s through ±π; the file wraps it to (−π, π].
        let mut text = String::from("# comment\n t , x , y , z , roll , pitch , yaw \n");
        for i in 0..=100 {
            let t = 0.05 * i as f64;
            let yaw = 2.0 + t;
            let wrapped = yaw - TAU * ((yaw + PI) / TAU).floor();
            text += &format!("{t},0,0,0,0.1,-0.2,{wrapped}\n");
        }
        let l = samples(&text);
        assert!(l.has_orientation());
        for i in 0..100 {
            let t = 1.0 + 3.0 * i as f64 / 100.0;
            let s = l.sample(t);
            let want = Rotation3::from_euler_angles(0.1, -0.2, 2.0 + t);
            assert!(
                (s.orientation.matrix() - want.matrix()).norm() < 1e-9,
                "t = {t}"
            );
            // Constant roll and pitch: ω = γ̇ ez.
            assert!((s.angular_velocity - Vector3::z()).norm() < 1e-9, "t = {t}");
            assert!(s.angular_acceleration.norm() < 1e-8);
        }
    }

    fn csv_err(text: &str) -> (usize, CsvProblem) {
        match TargetLaw::from_csv_str(text, "law.csv") {
            Err(TargetLawError::Csv {
                file,
                line,
                problem,
            }) => {
                assert_eq!(file, "law.csv");
                (line, problem)
            }
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("parsed: {text}"),
        }
    }

    #[test]
    fn csv_errors_give_line_and_problem() {
        let ok_rows = "0,0,0,0\n1,1,1,1\n2,2,2,2\n3,3,3,3\n";
        assert_eq!(csv_err(""), (1, CsvProblem::Empty));
        assert_eq!(
            csv_err(&format!("t,x,y\n{ok_rows}")),
            (1, CsvProblem::MissingColumn { column: "z" })
        );
        assert_eq!(
            csv_err(&format!("t,x,y,z,roll,yaw,pitch2\n{ok_rows}")),
            (
                1,
                CsvProblem::UnknownColumn {
                    column: "pitch2".into()
                }
            )
        );
        assert_eq!(
            csv_err("t,x,y,z,roll\n0,0,0,0,0\n"),
            (1, CsvProblem::MissingColumn { column: "pitch" })
        );
        assert_eq!(
            csv_err("t,x,y,z,X\n"),
            (1, CsvProblem::DuplicateColumn { column: "X".into() })
        );
        assert_eq!(
            csv_err("t,x,y,z\n0,0,0,0\n0.1,0,0,0\n0.2,0,abc,0\n0.3,0,0,0\n"),
            (
                4,
                CsvProblem::NonNumeric {
                    column: "y",
                    value: "abc".into()
                }
            )
        );
        assert_eq!(
            csv_err("# header follows\n\nt,x,y,z\n0,0,0,0\n# skipped\n0.1,0,0,0\n0.1,0,0,0\n"),
            (
                7,
                CsvProblem::TimeNotIncreasing {
                    previous: 0.1,
                    time: 0.1
                }
            )
        );
        assert_eq!(
            csv_err("t,x,y,z\n0,0,0,0\n1,0,0\n"),
            (
                3,
                CsvProblem::FieldCount {
                    expected: 4,
                    found: 3
                }
            )
        );
        assert_eq!(
            csv_err("t,x,y,z\n0,0,0,nan\n"),
            (
                2,
                CsvProblem::NonFinite {
                    column: "z",
                    value: "nan".into()
                }
            )
        );
        assert_eq!(
            csv_err("t,x,y,z\n0,0,0,0\n1,0,0,0\n\n2,0,0,0\n"),
            (5, CsvProblem::TooFewRows { rows: 3, min: 4 })
        );
        // Line numbers survive blank lines, comments and CRLF line ends.
        assert_eq!(
            csv_err("\r\n\r\nt,x,y,z\r\n0,0,0,0\r\n\r\n# c\r\n1,0,q,0\r\n").0,
            7
        );
        assert_eq!(csv_err("\n\n# c\nt,x,y\n").0, 4);
        assert_eq!(csv_err("t,x,y,z\n\n\n\n1,0,0,0\n1,0,0,0\n").0, 6);
        // A file without a header: the first row is read as one and rejected.
        assert_eq!(
            csv_err(ok_rows).1,
            CsvProblem::UnknownColumn { column: "0".into() }
        );
        let e = TargetLaw::from_csv_str("t,x,y,z\n0,0,0,0\n0.1,0,0,0\n0.2,0,abc,0\n", "a.csv")
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "a.csv:4: non-numeric value 'abc' in column 'y'"
        );
        // Column order is free and names are case-insensitive.
        let l = samples("Z,y,X,T\n0,0,0,0\n0,0,1,1\n0,0,2,2\n0,0,3,3\n");
        assert!((l.sample(1.5).velocity.x - 1.0).abs() < 1e-12);
    }

    #[test]
    fn csv_file_errors_name_the_path() {
        let e = TargetLaw::from_csv_file("/nonexistent/dir/law.csv").unwrap_err();
        assert!(matches!(e, TargetLawError::Io { .. }));
        assert!(e
            .to_string()
            .starts_with("/nonexistent/dir/law.csv: cannot read:"));
        let dir = std::env::temp_dir().join(format!("pursuit-target-law-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.csv");
        std::fs::write(&path, "t,x,y,z\n0,0,0,0\nx,0,0,0\n").unwrap();
        let e = TargetLaw::from_csv_file(&path).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("{}:3: non-numeric value 'x' in column 't'", path.display())
        );
        std::fs::write(&path, csv_of(|t| [t, 0.0, 0.0], 0.0, 0.1, 10)).unwrap();
        assert!(TargetLaw::from_csv_file(&path).is_ok());
        let _ = std::fs::remove_dir_all(&dir);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]

        #[test]
        fn random_expressions_never_panic(text in "[-+*/^(),. 0-9a-z_tπ$]{0,40}") {
            if let Ok(e) = Expression::parse(&text) {
                let _ = e.eval(0.7);
                let _ = e.eval(f64::NAN);
            }
        }

        #[test]
        fn random_token_soup_never_panics(
            parts in proptest::collection::vec(
                prop_oneof![
                    Just("t"), Just("+"), Just("-"), Just("*"), Just("/"), Just("^"), Just("**"),
                    Just("("), Just(")"), Just(","), Just("sin"), Just("atan2"), Just("pow"),
                    Just("pi"), Just("2"), Just("0.5"), Just("1e-3"), Just("x"), Just("abs"),
                ],
                0..30,
            )
        ) {
            let text = parts.concat();
            if let Ok(e) = Expression::parse(&text) {
                let j = e.eval(1.3);
                // A valid expression's derivative agrees with a finite difference where smooth.
                let (a, b) = (e.eval(1.3 + 1e-6).value, e.eval(1.3 - 1e-6).value);
                let fd = (a - b) / 2e-6;
                if j.value.is_finite() && fd.is_finite() && j.first.is_finite() && j.first.abs() < 1e3 {
                    prop_assert!((fd - j.first).abs() < 1e-3 * (1.0 + j.first.abs()), "{} : {} vs {}", text, j.first, fd);
                }
            }
        }

        #[test]
        fn random_csv_never_panics(text in "[-t,xyzrolpichaw0-9.e\n# ]{0,120}") {
            if let Ok(l) = TargetLaw::from_csv_str(&text, "p.csv") {
                let _ = l.sample(0.5);
            }
        }
    }
}
