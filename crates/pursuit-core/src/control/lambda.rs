//! The λ tuner (the paper's λ tuning section; docs/algorithm.md): choose λ each tick so that the angle φ between
//! the tool velocity `v = ṙ_f` and the target velocity `u = ṙ_d` keeps shrinking,
//! `d/dt cos φ(λ) > 0  ⇔  a·λ² + b·λ + c > 0`.
//!
//! Inputs: `e`, `ė`, `u = ṙ_d`, `v = ṙ_f`, `r̈_d` (3-vectors, or 6-vectors weighted, see
//! [`TunerInput`]), and `dt` since the last tick. Output: λ and the rule that chose it.
//!
//! Coefficients, with `P⊥x(y) = y − (x·y / x·x)·x`:
//! - exact: `a = e·P⊥v(u)`, `b = 2ξ·ė·P⊥v(u)`, `c = r̈_d·(P⊥u(v) + P⊥v(u))`;
//! - paper: `a = u·e`, `b = 2ξ·u·ė`, `c = 2·u·r̈_d − r̈_d·ė − (u·v)·A`, with
//!   `A = d/dt ln(|u|·|v|)` estimated from the previous tick (0 on the first).
//!
//! Selection (roots `λ1 < λ2`, `D = b² − 4ac`), the paper's rules with its typos fixed:
//! 1. `a > 0, D > 0`: admissible `λ > λ2`;
//! 2. `a < 0`: `λ = −b/(2a)` (the vertex: inside the roots if `D > 0`; if `D < 0` (6) cannot
//!    hold and the vertex minimises the growth of φ);
//! 3. `a > 0, D ≤ 0`: any λ;
//! 4. `a = 0, b > 0`: `λ > −c/b`;   5. `a = 0, b < 0`: `λ < −c/b`;  (`a = b = 0`: any λ if
//!    `c > 0`, else none).
//!
//! Policy ([`Selection::Nearest`], default): the admissible λ — every λ in `[λmin, λmax]` with
//! `aλ² + bλ + c > 0`, which for rule 1 is both sides of the roots and for rule 2 with `D > 0`
//! the whole interval between them — nearest to the preferred value (λ0 unless set). With
//! [`Selection::Paper`] the rules are applied literally (rule 1: above λ2 only; rule 2: the
//! vertex). Where nothing is admissible in the interval: the λ in the interval that maximises
//! `aλ² + bλ + c`. Then the interval clamp, then the rate limit
//! `|Δλ| ≤ λ̇max·dt`. While φ is undefined (`|u|` or `|v|` below `eps`, e.g. starting from rest)
//! λ is kept.

use nalgebra::Vector6;

/// Which coefficients of the quadratic inequality to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coefficients {
    /// Derived exactly from (6); needs no lagged estimate. Default.
    Exact,
    /// The paper's (7) with `A` estimated from the previous tick.
    Paper,
}

/// λ policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LambdaPolicy {
    /// Constant λ `[1/s]`.
    Fixed(f64),
    /// Online tuning.
    Adaptive(AdaptiveParams),
}

/// Parameters of the adaptive policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveParams {
    /// Lower bound `λmin` `[1/s]`.
    pub min: f64,
    /// Upper bound `λmax` `[1/s]`.
    pub max: f64,
    /// Rate limit `λ̇max` `[1/s²]`.
    pub rate: f64,
    /// Start value `λ0` `[1/s]`.
    pub initial: f64,
    /// Preferred value for the rules that admit many λ (default: `initial`).
    pub preferred: f64,
    /// Damping ξ of the law (enters `b`).
    pub xi: f64,
    /// Coefficient variant.
    pub coefficients: Coefficients,
    /// How λ is picked among admissible values.
    pub selection: Selection,
    /// Speeds below this make φ undefined `[m/s]`.
    pub eps: f64,
}

impl AdaptiveParams {
    /// The paper's setting: λ ∈ [3, 21] 1/s, |λ̇| ≤ 80 1/s², λ0 = 12, ξ = 0.8; exact
    /// coefficients, nearest selection.
    pub fn paper() -> AdaptiveParams {
        AdaptiveParams {
            min: 3.0,
            max: 21.0,
            rate: 80.0,
            initial: 12.0,
            preferred: 12.0,
            xi: 0.8,
            coefficients: Coefficients::Exact,
            selection: Selection::Nearest,
            eps: 1e-6,
        }
    }
}

/// Errors of λ policy parameters.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LambdaError {
    /// Bounds not `0 < min ≤ initial ≤ max`, or non-finite values.
    #[error("lambda: need 0 < min ({min}) <= initial ({initial}) <= max ({max}), finite")]
    Bounds {
        /// λmin.
        min: f64,
        /// λ0.
        initial: f64,
        /// λmax.
        max: f64,
    },
    /// Rate limit not positive.
    #[error("lambda: rate ({0}) must be positive")]
    Rate(f64),
    /// Fixed λ not positive.
    #[error("lambda: value ({0}) must be positive and finite")]
    Value(f64),
}

impl LambdaPolicy {
    /// Check the parameters.
    pub fn validate(&self) -> Result<(), LambdaError> {
        match *self {
            LambdaPolicy::Fixed(v) if !(v > 0.0 && v.is_finite()) => Err(LambdaError::Value(v)),
            LambdaPolicy::Fixed(_) => Ok(()),
            LambdaPolicy::Adaptive(p) => {
                let ok = [p.min, p.max, p.initial, p.preferred]
                    .iter()
                    .all(|v| v.is_finite())
                    && p.min > 0.0
                    && p.min <= p.initial
                    && p.initial <= p.max;
                if !ok {
                    return Err(LambdaError::Bounds {
                        min: p.min,
                        initial: p.initial,
                        max: p.max,
                    });
                }
                if p.rate.is_nan() || p.rate <= 0.0 {
                    return Err(LambdaError::Rate(p.rate));
                }
                Ok(())
            }
        }
    }

    /// λ at the start.
    pub fn initial(&self) -> f64 {
        match *self {
            LambdaPolicy::Fixed(v) => v,
            LambdaPolicy::Adaptive(p) => p.initial,
        }
    }
}

/// Which selection rule decided λ at a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rule {
    /// Fixed policy.
    Fixed,
    /// φ undefined: λ kept.
    Undefined,
    /// Rule 1: `a > 0, D > 0`, λ > λ2.
    AboveRoots,
    /// Rule 2: `a < 0`, vertex.
    Vertex,
    /// Rule 3: `a > 0, D ≤ 0`, any λ.
    Any,
    /// Rule 4: `a = 0, b > 0`.
    LinearAbove,
    /// Rule 5: `a = 0, b < 0`.
    LinearBelow,
    /// No admissible λ in the interval: maximiser of the quadratic taken.
    NoneAdmissible,
}

/// State of the tuner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LambdaState {
    /// Current λ `[1/s]`.
    pub lambda: f64,
    /// `ln(|u||v|)` at the previous tick (paper coefficients), if defined.
    prev_log_norm: Option<f64>,
}

/// Inputs of one tuner step. Vectors are 6-D with rows weighted by the caller: for a position
/// task the angular rows are zero.
#[derive(Debug, Clone, Copy)]
pub struct TunerInput {
    /// Error `e`.
    pub e: Vector6<f64>,
    /// Error rate `ė`.
    pub e_dot: Vector6<f64>,
    /// Target velocity `u = ṙ_d`.
    pub u: Vector6<f64>,
    /// Tool velocity `v = ṙ_f`.
    pub v: Vector6<f64>,
    /// Target acceleration `r̈_d`.
    pub target_accel: Vector6<f64>,
}

/// Output of one tuner step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TunerOutput {
    /// λ to use for this tick `[1/s]`.
    pub lambda: f64,
    /// The rule that decided.
    pub rule: Rule,
    /// Coefficients `(a, b, c)` (zeros when undefined).
    pub coefficients: (f64, f64, f64),
    /// Angle φ between `v` and `u` `[rad]`, if defined.
    pub phi: Option<f64>,
}

/// The λ tuner block: immutable policy, state in [`LambdaState`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LambdaTuner {
    /// The policy.
    pub policy: LambdaPolicy,
}

/// `y − (x·y / x·x)·x`.
fn perp(x: &Vector6<f64>, y: &Vector6<f64>) -> Vector6<f64> {
    y - x * (x.dot(y) / x.dot(x))
}

/// Angle between two vectors `[rad]`, if both are longer than `eps`.
pub fn angle_between(u: &Vector6<f64>, v: &Vector6<f64>, eps: f64) -> Option<f64> {
    let (nu, nv) = (u.norm(), v.norm());
    if nu <= eps || nv <= eps {
        return None;
    }
    // atan2 form: accurate for small and large angles.
    let cross2 = (nu * nv).powi(2) - u.dot(v).powi(2);
    Some(cross2.max(0.0).sqrt().atan2(u.dot(v)))
}

impl TunerOutput {
    /// No decision (φ undefined, or no tuner step this tick): λ kept at `lambda`.
    pub fn undefined(lambda: f64) -> TunerOutput {
        TunerOutput {
            lambda,
            rule: Rule::Undefined,
            coefficients: (0.0, 0.0, 0.0),
            phi: None,
        }
    }
}

impl LambdaTuner {
    /// The start state.
    pub fn init(&self) -> LambdaState {
        LambdaState {
            lambda: self.policy.initial(),
            prev_log_norm: None,
        }
    }

    /// Choose λ for this tick; `dt` is the time since the previous step `[s]`.
    pub fn step(&self, state: &mut LambdaState, input: &TunerInput, dt: f64) -> TunerOutput {
        let p = match self.policy {
            LambdaPolicy::Fixed(v) => {
                state.lambda = v;
                let phi = angle_between(&input.u, &input.v, 1e-9);
                return TunerOutput {
                    lambda: v,
                    rule: Rule::Fixed,
                    coefficients: (0.0, 0.0, 0.0),
                    phi,
                };
            }
            LambdaPolicy::Adaptive(p) => p,
        };
        let (u, v) = (&input.u, &input.v);
        let phi = angle_between(u, v, p.eps);
        if phi.is_none() {
            state.prev_log_norm = None;
            return TunerOutput::undefined(state.lambda);
        }
        let (a, b, c) = match p.coefficients {
            Coefficients::Exact => {
                let pv_u = perp(v, u);
                let pu_v = perp(u, v);
                (
                    input.e.dot(&pv_u),
                    2.0 * p.xi * input.e_dot.dot(&pv_u),
                    input.target_accel.dot(&(pu_v + pv_u)),
                )
            }
            Coefficients::Paper => {
                let log_norm = (u.norm() * v.norm()).ln();
                let big_a = match state.prev_log_norm {
                    Some(prev) if dt > 0.0 => (log_norm - prev) / dt,
                    _ => 0.0,
                };
                state.prev_log_norm = Some(log_norm);
                (
                    u.dot(&input.e),
                    2.0 * p.xi * u.dot(&input.e_dot),
                    2.0 * u.dot(&input.target_accel)
                        - input.target_accel.dot(&input.e_dot)
                        - u.dot(v) * big_a,
                )
            }
        };
        let (target, rule) = select(a, b, c, p.min, p.max, p.preferred, p.selection);
        let target = target.clamp(p.min, p.max);
        let max_step = p.rate * dt.max(0.0);
        let lambda =
            (state.lambda + (target - state.lambda).clamp(-max_step, max_step)).clamp(p.min, p.max);
        state.lambda = lambda;
        TunerOutput {
            lambda,
            rule,
            coefficients: (a, b, c),
            phi,
        }
    }
}

/// How λ is picked where the inequality admits many values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// The admissible λ (every λ in `[λmin, λmax]` with `aλ² + bλ + c > 0`, whichever rule
    /// applies) nearest to the preferred value. Default.
    Nearest,
    /// The paper's rules literally: rule 1 only above the larger root, rule 2 the vertex.
    Paper,
}

/// The rule of the paper that the signs of `a`, `D` (and `b`) select.
pub fn classify(a: f64, b: f64, c: f64) -> Rule {
    let scale = a.abs().max(b.abs()).max(c.abs());
    if scale == 0.0 || a.abs() <= 1e-12 * scale {
        return if b.abs() <= 1e-12 * scale {
            if c > 0.0 {
                Rule::Any
            } else {
                Rule::NoneAdmissible
            }
        } else if b > 0.0 {
            Rule::LinearAbove
        } else {
            Rule::LinearBelow
        };
    }
    if a < 0.0 {
        Rule::Vertex
    } else if b * b - 4.0 * a * c > 0.0 {
        Rule::AboveRoots
    } else {
        Rule::Any
    }
}

/// Roots `λ1 ≤ λ2` of `aλ² + bλ + c` (a ≠ 0, D > 0), computed stably.
fn roots(a: f64, b: f64, c: f64) -> Option<(f64, f64)> {
    let disc = b * b - 4.0 * a * c;
    if disc <= 0.0 {
        return None;
    }
    let q = -0.5 * (b + b.signum() * disc.sqrt());
    let (r1, r2) = if q == 0.0 { (0.0, 0.0) } else { (q / a, c / q) };
    Some((r1.min(r2), r1.max(r2)))
}

/// Apply the selection rules; returns the chosen λ (before rate limiting) and the rule that
/// applied ([`Rule::NoneAdmissible`] when no λ of the interval satisfies the rule, in which case
/// the interval's maximiser of `aλ² + bλ + c` is returned).
pub fn select(
    a: f64,
    b: f64,
    c: f64,
    lo: f64,
    hi: f64,
    preferred: f64,
    selection: Selection,
) -> (f64, Rule) {
    let rule = classify(a, b, c);
    // nearest point of [from, to] ∩ [lo, hi] to `preferred`
    let nearest_in = |from: f64, to: f64| -> Option<f64> {
        let (l, h) = (from.max(lo), to.min(hi));
        (l <= h).then(|| preferred.clamp(l, h))
    };
    let closer = |x: Option<f64>, y: Option<f64>| match (x, y) {
        (Some(x), Some(y)) => Some(if (x - preferred).abs() <= (y - preferred).abs() {
            x
        } else {
            y
        }),
        (x, y) => x.or(y),
    };
    let fallback = || -> f64 {
        let f = |x: f64| a * x * x + b * x + c;
        let mut best = if f(lo) >= f(hi) { lo } else { hi };
        if a < 0.0 {
            let vtx = (-b / (2.0 * a)).clamp(lo, hi);
            if f(vtx) > f(best) {
                best = vtx;
            }
        }
        best
    };
    let inf = f64::INFINITY;
    let chosen = match rule {
        Rule::Any => Some(preferred.clamp(lo, hi)),
        Rule::LinearAbove => nearest_in(-c / b, inf),
        Rule::LinearBelow => nearest_in(-inf, -c / b),
        Rule::AboveRoots => roots(a, b, c).and_then(|(l1, l2)| match selection {
            Selection::Paper => nearest_in(l2, inf),
            Selection::Nearest => closer(nearest_in(l2, inf), nearest_in(-inf, l1)),
        }),
        Rule::Vertex => match selection {
            Selection::Paper => Some((-b / (2.0 * a)).clamp(lo, hi)),
            Selection::Nearest => roots(a, b, c).and_then(|(l1, l2)| nearest_in(l1, l2)),
        },
        _ => None,
    };
    match chosen {
        Some(l) => (l, rule),
        None => (fallback(), Rule::NoneAdmissible),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LO: f64 = 3.0;
    const HI: f64 = 21.0;

    #[test]
    fn rule1_above_larger_root() {
        // (λ − 5)(λ − 10) = λ² − 15λ + 50: admissible λ > 10 (paper), preferred 12 → 12
        assert_eq!(
            select(1.0, -15.0, 50.0, LO, HI, 12.0, Selection::Paper),
            (12.0, Rule::AboveRoots)
        );
        // preferred 8 → nearest admissible is the root 10
        let (l, r) = select(1.0, -15.0, 50.0, LO, HI, 8.0, Selection::Paper);
        assert!((l - 10.0).abs() < 1e-12 && r == Rule::AboveRoots);
        // roots above the interval: none admissible → maximiser of the quadratic on [3, 21]
        let (l, r) = select(1.0, -45.0, 500.0, LO, HI, 12.0, Selection::Paper); // roots 20, 25
        assert_eq!(r, Rule::NoneAdmissible);
        assert_eq!(l, LO); // f(3) = 374 > f(21) = −4
    }

    #[test]
    fn rule2_vertex() {
        // −(λ − 4)(λ − 8): vertex 6
        let (l, r) = select(-1.0, 12.0, -32.0, LO, HI, 12.0, Selection::Paper);
        assert!((l - 6.0).abs() < 1e-12 && r == Rule::Vertex);
        // D < 0: still the vertex, clamped into the interval
        let (l, _) = select(-1.0, 2.0, -5.0, LO, HI, 12.0, Selection::Paper); // vertex 1 → 3
        assert_eq!(l, LO);
    }

    #[test]
    fn nearest_selection_uses_the_whole_admissible_set() {
        // rule 2 with D > 0: −(λ − 4)(λ − 14) > 0 on (4, 14): nearest to 12 is 12 (paper: vertex 9)
        assert_eq!(
            select(-1.0, 18.0, -56.0, LO, HI, 12.0, Selection::Nearest),
            (12.0, Rule::Vertex)
        );
        assert_eq!(
            select(-1.0, 18.0, -56.0, LO, HI, 12.0, Selection::Paper).0,
            9.0
        );
        // rule 2, D < 0: nothing admissible → maximiser = vertex, clamped
        assert_eq!(
            select(-1.0, 2.0, -5.0, LO, HI, 12.0, Selection::Nearest),
            (LO, Rule::NoneAdmissible)
        );
        // rule 1: (λ − 5)(λ − 10) > 0: λ < 5 or λ > 10; preferred 6 → 5 (paper: 10)
        assert_eq!(
            select(1.0, -15.0, 50.0, LO, HI, 6.0, Selection::Nearest).0,
            5.0
        );
        assert_eq!(
            select(1.0, -15.0, 50.0, LO, HI, 6.0, Selection::Paper).0,
            10.0
        );
    }

    #[test]
    fn rule3_any_keeps_preferred() {
        assert_eq!(
            select(1.0, 0.0, 1.0, LO, HI, 12.0, Selection::Paper),
            (12.0, Rule::Any)
        );
    }

    #[test]
    fn rules4_5_linear() {
        // 2λ − 30 > 0: λ > 15
        assert_eq!(
            select(0.0, 2.0, -30.0, LO, HI, 12.0, Selection::Paper),
            (15.0, Rule::LinearAbove)
        );
        // −2λ + 10 > 0: λ < 5
        assert_eq!(
            select(0.0, -2.0, 10.0, LO, HI, 12.0, Selection::Paper),
            (5.0, Rule::LinearBelow)
        );
        // −2λ + 2 > 0: λ < 1, outside → maximiser: λ = 3
        assert_eq!(
            select(0.0, -2.0, 2.0, LO, HI, 12.0, Selection::Paper),
            (3.0, Rule::NoneAdmissible)
        );
    }

    fn adaptive(rate: f64) -> LambdaTuner {
        LambdaTuner {
            policy: LambdaPolicy::Adaptive(AdaptiveParams {
                min: LO,
                max: HI,
                rate,
                ..AdaptiveParams::paper()
            }),
        }
    }

    fn input_for(a: f64, b_over_2xi: f64) -> TunerInput {
        // u = x̂, v = ŷ: P⊥v(u) = x̂, P⊥u(v) = ŷ. Then a = e_x, b = 2ξ ė_x, c = r̈_d·(x̂ + ŷ).
        let mut t = TunerInput {
            e: Vector6::zeros(),
            e_dot: Vector6::zeros(),
            u: Vector6::zeros(),
            v: Vector6::zeros(),
            target_accel: Vector6::zeros(),
        };
        t.u[0] = 1.0;
        t.v[1] = 1.0;
        t.e[0] = a;
        t.e_dot[0] = b_over_2xi;
        t.target_accel[0] = -400.0; // c = −400
        t
    }

    #[test]
    fn rate_limit_and_interval_clamp() {
        let tuner = adaptive(80.0);
        let mut s = tuner.init();
        // a = 1, b = 0, c = −400: admissible λ > 20 → target 20, but the rate limit allows 0.8/tick
        let inp = input_for(1.0, 0.0);
        let out = tuner.step(&mut s, &inp, 0.01);
        assert_eq!(out.rule, Rule::AboveRoots);
        assert!((out.lambda - 12.8).abs() < 1e-12);
        for _ in 0..100 {
            tuner.step(&mut s, &inp, 0.01);
        }
        assert!((s.lambda - 20.0).abs() < 1e-9);
        // a = 1, c = −900: root 30, outside [3, 21]: maximiser of λ² − 900 on the interval: 21
        let mut inp2 = inp;
        inp2.target_accel[0] = -900.0;
        for _ in 0..100 {
            tuner.step(&mut s, &inp2, 0.01);
        }
        assert_eq!(s.lambda, 21.0);
    }

    #[test]
    fn undefined_phi_keeps_lambda() {
        let tuner = adaptive(80.0);
        let mut s = tuner.init();
        let mut inp = input_for(1.0, 0.0);
        inp.v = Vector6::zeros();
        let out = tuner.step(&mut s, &inp, 0.01);
        assert_eq!(
            (out.lambda, out.rule, out.phi),
            (12.0, Rule::Undefined, None)
        );
    }

    #[test]
    fn exact_coefficients_predict_the_sign_of_dcosphi() {
        // d/dt cos φ for v̇ = r̈_d + 2ξλė + λ²e, by finite difference, vs aλ² + bλ + c.
        let u = Vector6::new(0.3, -0.2, 0.1, 0.0, 0.0, 0.0);
        let v = Vector6::new(0.1, 0.4, -0.3, 0.0, 0.0, 0.0);
        let e = Vector6::new(0.05, 0.02, -0.04, 0.0, 0.0, 0.0);
        let ed = Vector6::new(-0.1, 0.3, 0.2, 0.0, 0.0, 0.0);
        let ad = Vector6::new(0.5, -0.7, 0.2, 0.0, 0.0, 0.0);
        let xi = 0.8;
        let pv_u = perp(&v, &u);
        let pu_v = perp(&u, &v);
        let (a, b, c) = (
            e.dot(&pv_u),
            2.0 * xi * ed.dot(&pv_u),
            ad.dot(&(pu_v + pv_u)),
        );
        for lambda in [1.0, 5.0, 12.0, 30.0] {
            let vdot = ad + ed * (2.0 * xi * lambda) + e * (lambda * lambda);
            let cos = |h: f64| {
                let (uu, vv) = (u + ad * h, v + vdot * h);
                uu.dot(&vv) / (uu.norm() * vv.norm())
            };
            let h = 1e-6;
            let dcos = (cos(h) - cos(-h)) / (2.0 * h) * u.norm() * v.norm();
            let quad = a * lambda * lambda + b * lambda + c;
            assert!(
                (dcos - quad).abs() < 1e-6 * (1.0 + quad.abs()),
                "λ={lambda}: {dcos} vs {quad}"
            );
        }
    }
}
