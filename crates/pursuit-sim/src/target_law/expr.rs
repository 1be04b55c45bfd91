//! Expressions compiled to postfix programs and evaluated on second-order dual numbers
//! (value, first and second derivative in one pass: exact ṙ_d and r̈_d). Hand-written because
//! the evaluation runs every tick: no allocation, no tree walk, constants folded at parse time.

#[allow(unused_imports)]
use super::*;

// ------------------------------------------------------------------------------------------------
// Expression laws
// ------------------------------------------------------------------------------------------------

/// A law given by expressions in `t`; built by [`TargetLaw::from_expressions`].
#[derive(Debug, Clone)]
pub struct ExprLaw {
    pub(super) position: [Expression; 3],
    pub(super) rpy: Option<[Expression; 3]>,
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

    pub(super) fn sample(&self, t: f64) -> TargetState {
        let xyz = [0, 1, 2].map(|i| self.position[i].eval(t));
        let rpy = self.rpy.as_ref().map(|r| [0, 1, 2].map(|i| r[i].eval(t)));
        state_from_jets(xyz, rpy)
    }
}

/// A compiled scalar expression in `t` (see the module documentation for the language).
#[derive(Debug, Clone)]
pub struct Expression {
    pub(super) source: String,
    pub(super) program: Vec<Op>,
    pub(super) stack: usize,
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
pub(super) enum Leaf {
    T,
    /// `t·a + b`
    Linear(f64, f64),
    Const(f64),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Func {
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
pub(super) enum Unary {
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
pub(super) enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Atan2,
}

/// Postfix instruction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Op {
    Push(Leaf),
    Unary(Unary),
    Binary(Binary),
}

pub(super) fn stack_depth(program: &[Op]) -> usize {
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
pub(super) fn run<const N: usize>(program: &[Op], t: f64) -> D2 {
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
pub(super) fn fuse(program: Vec<Op>) -> Vec<Op> {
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
pub(super) fn apply_unary(u: Unary, x: D2) -> D2 {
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
pub(super) fn apply_binary(b: Binary, x: D2, y: D2) -> D2 {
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
pub(super) fn chain(x: D2, f0: f64, f1: f64, f2: f64) -> D2 {
    if x.v1 == 0.0 && x.v2 == 0.0 {
        // Constant argument: avoid 0·∞ from singular derivatives (e.g. 0^0.5).
        return D2::from_re(f0);
    }
    D2::new(f0, x.v1 * f1, x.v2 * f1 + x.v1 * x.v1 * f2)
}

/// `x^n` for a constant `n`, well defined at `x = 0` (`t^2.5`) and for `x < 0` with integer `n`.
#[inline]
pub(super) fn pow_const(x: D2, n: f64) -> D2 {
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
