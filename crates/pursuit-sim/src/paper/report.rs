//! The study's report (markdown): the metrics table, the stability analysis, one paragraph per
//! conclusion of the paper, the replays.

#[allow(unused_imports)]
use super::*;

pub(super) fn find<'a>(results: &'a [CaseResult], t: f64, mode: &str) -> Option<&'a CaseResult> {
    results
        .iter()
        .find(|r| r.case.drive_t == t && r.case.lambda_mode == mode)
}

pub(super) fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("never".into(), |v| format!("{v:.digits$}"))
}

/// The report's section on the predicted stability edge.
pub(super) fn stability_section(table: &Result<Vec<StabilityRow>, StabilityError>) -> String {
    let rows = match table {
        Ok(rows) => rows,
        Err(e) => return format!("Stability analysis failed: {e}.\n\n"),
    };
    let mut s = String::from("## Predicted stability edge\n\n");
    s.push_str("The linearised loop (`docs/stability.md`, `pursuit tune`) is stable for λ < λcrit; the paper chose λmax by trial. The discrete columns are informative: a controller every h with one period of latency, acceleration / position hold (the paper's model is continuous).\n\n");
    s.push_str(
        "| T [s] | ζ | paper's λmax | λcrit, continuous | λmax / λcrit | least damping at λmax |",
    );
    for (h, d) in DISCRETE_CONTROLLERS {
        s.push_str(&format!(" λcrit h = {} ms, d = {d} |", h * 1e3));
    }
    s.push_str("\n|---|---|---|---|---|---|");
    for _ in DISCRETE_CONTROLLERS {
        s.push_str("---|");
    }
    s.push('\n');
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {:.2} | {:.2} | {:.3} |",
            r.drive_t,
            r.drive_zeta,
            r.paper_lambda_max,
            r.lambda_crit,
            r.paper_lambda_max / r.lambda_crit,
            r.damping_at_paper_max
        ));
        for (h, d) in DISCRETE_CONTROLLERS {
            let v = |hold| discrete_crit(r, h, d, hold).map_or("–".into(), |v| format!("{v:.2}"));
            s.push_str(&format!(
                " {} / {} |",
                v(Hold::Acceleration),
                v(Hold::Position)
            ));
        }
        s.push('\n');
    }
    s.push('\n');
    for r in rows {
        let over: Vec<String> = r
            .discrete
            .iter()
            .filter(|d| r.paper_lambda_max >= d.lambda_crit)
            .map(|d| {
                format!(
                    "h = {} ms, d = {}, {} hold (λcrit {:.2})",
                    d.period_s * 1e3,
                    d.delay,
                    d.hold,
                    d.lambda_crit
                )
            })
            .collect();
        if !over.is_empty() {
            s.push_str(&format!(
                "At T = {} s the paper's λmax = {} would be unstable on a real controller with {}.\n\n",
                r.drive_t,
                r.paper_lambda_max,
                over.join("; ")
            ));
        }
    }
    s
}

/// The report's heading and metrics table, one row per case.
pub(super) fn metrics_table(results: &[CaseResult]) -> String {
    let mut s = String::new();
    s.push_str("# The paper's study, reproduced\n\n");
    s.push_str("Stebulyanin & Sinitsyn (2011): KUKA KR 30-3 transport axes, target law (9), |e(0)| = 0.8 m (tool 0.8 m above the target's start), ξ = 0.8, second-order drives (ζ = 0.55), continuous model (RK4, step 0.2 ms, law evaluated at every stage), 6 s.\n\n");
    s.push_str("| T [s] | λ mode | λ range | fig. | settle [s] | final \\|e\\| [m] | max \\|e\\| after settle [m] | φ rise [deg] | max q̇ [rad/s] | max q̈ [rad/s²] | ticks over the KR 30-3 limits | diverged |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in results {
        let c = &r.case;
        let m = &r.summary;
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.2e} | {} | {:.1} | {:.2} | {:.1} | {} | {} |\n",
            c.drive_t,
            c.lambda_mode,
            if c.lambda_min == c.lambda_max {
                format!("{}", c.lambda_min)
            } else {
                format!(
                    "[{}, {}], λ0 = {}",
                    c.lambda_min, c.lambda_max, c.lambda_initial
                )
            },
            c.figure.map_or("–".into(), |f| f.to_string()),
            fmt_opt(m.settle_time_s, 3),
            m.final_error_m,
            m.max_error_after_settle_m
                .map_or("–".into(), |v| format!("{v:.2e}")),
            m.phi_rise_deg,
            m.max_joint_speed,
            m.max_joint_accel,
            m.limit_violations,
            m.diverged_reason
                .as_deref()
                .map_or("no".to_string(), |r| format!("yes ({r})")),
        ));
    }
    s.push_str("\nThe paper models no joint limits, so the study runs the unconstrained law (`[limits] enforce = false`); the column before last counts the integration steps in which the program exceeded the real KR 30-3's joint speed limits (140/126/140 °/s) — with `enforce = true` (the default for scenarios) the program never does.\n");
    s
}

/// The verdict's words.
pub(super) fn yes(b: bool) -> &'static str {
    if b {
        "**reproduced**"
    } else {
        "**not reproduced**"
    }
}

/// Conclusion 1: λ steers the pursuit; the tuning keeps λ0's speed with a more monotone φ.
pub(super) fn conclusion_1(results: &[CaseResult]) -> String {
    let mut s = String::new();
    if let (Some(lmin), Some(l0), Some(lmax), Some(ad)) = (
        find(results, 0.018, "min"),
        find(results, 0.018, "nominal"),
        find(results, 0.018, "max"),
        find(results, 0.018, "adaptive"),
    ) {
        let st = |r: &CaseResult| r.summary.settle_time_s.unwrap_or(f64::INFINITY);
        let slow = st(lmin) > st(l0);
        let oscill = lmax.summary.phi_rise_deg > l0.summary.phi_rise_deg;
        let same_speed = st(ad) <= 1.1 * st(l0);
        let smoother = ad.summary.phi_rise_deg < l0.summary.phi_rise_deg;
        s.push_str("## Conclusion 1: λ steers the pursuit; the tuning keeps λ0's speed with a more monotone φ\n\n");
        s.push_str(&format!(
            "At T = 0.018 s, constant λ = λmin settles in {} s against {} s for λ0 ({}), and λ = λmax oscillates: φ rises by {:.1}° in total against {:.1}° for λ0 ({}). The adaptive λ settles in {} s ({:+.0} % of λ0's time; within 10 %: {}) with a total φ rise of {:.1}° against λ0's {:.1}° ({}). Overall: {}.\n\n",
            fmt_opt(lmin.summary.settle_time_s, 3),
            fmt_opt(l0.summary.settle_time_s, 3),
            if slow { "slower, as in Fig. 2" } else { "not slower" },
            lmax.summary.phi_rise_deg,
            l0.summary.phi_rise_deg,
            if oscill { "as in Fig. 4" } else { "not more oscillatory" },
            fmt_opt(ad.summary.settle_time_s, 3),
            100.0 * (st(ad) / st(l0) - 1.0),
            if same_speed { "yes" } else { "no" },
            ad.summary.phi_rise_deg,
            l0.summary.phi_rise_deg,
            if smoother { "φ more monotone, Fig. 5 vs Fig. 3" } else { "φ not more monotone" },
            yes(slow && oscill && same_speed && smoother),
        ));
    }
    s
}

/// Conclusion 2: slower drives reduce the benefit; the method needs fast drives.
pub(super) fn conclusion_2(
    results: &[CaseResult],
    stability: &Result<Vec<StabilityRow>, StabilityError>,
) -> String {
    let mut s = String::new();
    if let (Some(l0f), Some(adf), Some(l0s), Some(ads), Some(maxs), Some(fixed21)) = (
        find(results, 0.018, "nominal"),
        find(results, 0.018, "adaptive"),
        find(results, 0.036, "nominal"),
        find(results, 0.036, "adaptive"),
        find(results, 0.036, "max"),
        find(results, 0.036, "fixed"),
    ) {
        let gain =
            |l0: &CaseResult, ad: &CaseResult| l0.summary.phi_rise_deg - ad.summary.phi_rise_deg;
        let (gf, gs) = (gain(l0f, adf), gain(l0s, ads));
        let unstable21 = fixed21.summary.diverged || fixed21.summary.settle_time_s.is_none();
        let settles11 = maxs.summary.settle_time_s.is_some();
        s.push_str(
            "## Conclusion 2: slower drives reduce the benefit; the method needs fast drives\n\n",
        );
        let edge = |t: f64| {
            stability
                .as_ref()
                .ok()
                .and_then(|rows| rows.iter().find(|r| r.drive_t == t))
        };
        let explained = match (edge(0.018), edge(0.036)) {
            (Some(fast), Some(slow)) => format!(
                " The linear analysis predicts it: λcrit = ζξ/(T(ξ² + ζ²)) is {:.2} 1/s at T = 0.036 s, so λ = {} > λcrit is unstable there, while at T = 0.018 s λcrit = {:.2} > {}; and λmax = {} < {:.2} is stable (least damped pair ζ = {:.2}).",
                slow.lambda_crit,
                fixed21.case.lambda_min,
                fast.lambda_crit,
                fast.paper_lambda_max,
                slow.paper_lambda_max,
                slow.lambda_crit,
                slow.damping_at_paper_max,
            ),
            _ => String::new(),
        };
        // The benefit, measured two ways: the speed the tuning can reach (the adaptive case's
        // settling time) and the φ smoothing it brings over constant λ0 (absolute and relative).
        let settle = |r: &CaseResult| r.summary.settle_time_s.unwrap_or(f64::INFINITY);
        let slower = settle(ads) > settle(adf);
        let rel = |g: f64, l0: &CaseResult| 100.0 * g / l0.summary.phi_rise_deg.max(1e-12);
        let (rf, rs) = (rel(gf, l0f), rel(gs, l0s));
        let smoothing_reduced = gs < gf && rs < rf;
        let verdict = match (unstable21 && settles11 && slower, smoothing_reduced) {
            (true, true) => "**reproduced**",
            (true, false) => "**partly reproduced** (the need for fast drives is; a smaller φ-smoothing benefit with slow drives is not)",
            (false, _) => "**not reproduced**",
        };
        s.push_str(&format!(
            "With the drives' time constant doubled (T = 0.036 s), λ = 21 {} ({}), so λmax had to come down: with λmax = 11 the loop {} (settle {} s).{explained} With the lower λmax the tuned pursuit is slower: the adaptive case settles in {} s against {} s with the fast drives ({}). The φ smoothing the tuning brings over constant λ0 is {:.1}° ({:.0} % of λ0's φ rise) at T = 0.018 s and {:.1}° ({:.0} %) at T = 0.036 s ({}). Overall: {}.\n",
            if unstable21 { "no longer settles" } else { "still settles" },
            fixed21.summary.diverged_reason.clone().unwrap_or_else(|| format!("settle {}", fmt_opt(fixed21.summary.settle_time_s, 3))),
            if settles11 { "settles" } else { "does not settle" },
            fmt_opt(maxs.summary.settle_time_s, 3),
            fmt_opt(ads.summary.settle_time_s, 3),
            fmt_opt(adf.summary.settle_time_s, 3),
            if slower { "the method needs fast drives" } else { "no slower" },
            gf,
            rf,
            gs,
            rs,
            if smoothing_reduced { "smaller with the slower drives" } else { "not smaller with the slower drives" },
            verdict,
        ));
    }
    s
}

/// The study's report (markdown): metrics table, then one paragraph per conclusion of the paper,
/// each saying — from the numbers — whether it is reproduced.
pub fn report(results: &[CaseResult]) -> String {
    let mut s = metrics_table(results);
    s.push('\n');
    let stability = stability_table();
    s.push_str(&stability_section(&stability));
    s.push_str(&conclusion_1(results));
    s.push_str(&conclusion_2(results, &stability));
    s.push_str(
        "\nPlots: `plots/` (per case |e| and φ as the paper's Figs. 2–9; overlays per drive).\n",
    );
    s.push_str(&replay_section(results));
    s
}

/// The report's links to each case's plot and replay.
pub(super) fn replay_section(results: &[CaseResult]) -> String {
    let mut s = String::from("\n## Replays\n\n");
    s.push_str("Each case's motion (`docs/replay.md`): the arm as a stick figure through its joint frames, the target (ring) and the tool's (blue) and target's (magenta) paths; a perspective view and the front, side and top views at fixed scale.\n\n");
    if let Some(ad) = find(results, 0.018, "adaptive") {
        s.push_str(&format!(
            "![{}](plots/{}_replay.gif)\n\n",
            ad.case.label(),
            ad.case.slug()
        ));
    }
    s.push_str("| case | plot | replay |\n|---|---|---|\n");
    for r in results {
        let slug = r.case.slug();
        s.push_str(&format!(
            "| T = {} s, {}{} | [{slug}.png](plots/{slug}.png) | [{slug}_replay.gif](plots/{slug}_replay.gif) |\n",
            r.case.drive_t,
            r.case.label(),
            r.case.figure.map_or(String::new(), |f| format!(" (Fig. {f})")),
        ));
    }
    s
}
