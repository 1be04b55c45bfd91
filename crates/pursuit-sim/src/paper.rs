//! `pursuit paper`: the paper's study (Stebulyanin & Sinitsyn 2011, §4) with embedded defaults.
//!
//! KR 30-3 transport axes, target law (9), the tool 0.8 m above the target's start, ξ = 0.8,
//! λ ∈ [3, 21], |λ̇| ≤ 80, λ0 = 12, drives T = 0.018 s, ζ = 0.55 (Figs. 2–5); T = 0.036 s with
//! λmax = 11, λ0 = 7 (Figs. 6–9); and T = 0.036 s with λ = 21 fixed, to show why the paper
//! lowered λmax.

use std::path::{Path, PathBuf};

use pursuit_core::stability::{
    critical_lambda, least_damping, Hold, LoopParams, Sampling, StabilityError, Timing,
};
use serde::Serialize;

use crate::output::{write_json, CsvTrace, OutputError, PlotSeries, RunError};
use crate::plot::{write_line_chart, write_two_panel, LineChart, Series};
use crate::replay::{Replay, ReplayOptions};
use crate::scenario::{LoadOptions, Scenario};
use crate::sim::Summary;

/// The target law (9) of the paper, metres and seconds.
pub const TARGET_LAW: [&str; 3] = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"];

/// One case of the study.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PaperCase {
    /// Drive time constant `[s]`.
    #[serde(rename = "drive_T")]
    pub drive_t: f64,
    /// Drive damping.
    pub drive_zeta: f64,
    /// "min" | "nominal" | "max" | "adaptive" | "fixed".
    pub lambda_mode: &'static str,
    /// λmin of the case (= λ for constant cases).
    pub lambda_min: f64,
    /// λmax of the case (= λ for constant cases).
    pub lambda_max: f64,
    /// λ0 for the adaptive case.
    pub lambda_initial: f64,
    /// The paper's figure, if any.
    pub figure: Option<u32>,
}

impl PaperCase {
    /// Directory name of the case.
    pub fn slug(&self) -> String {
        format!("T{:03.0}_{}", self.drive_t * 1000.0, self.lambda_mode)
    }

    /// λ of a constant case.
    fn constant_lambda(&self) -> Option<f64> {
        (self.lambda_mode != "adaptive").then_some(self.lambda_min)
    }

    /// Legend label.
    pub fn label(&self) -> String {
        match self.constant_lambda() {
            Some(l) => format!("λ = {l} ({})", self.lambda_mode),
            None => format!("adaptive λ ∈ [{}, {}]", self.lambda_min, self.lambda_max),
        }
    }

    /// The scenario file of the case (TOML), as `pursuit run` takes it.
    pub fn scenario_toml(&self) -> String {
        let lambda = match self.constant_lambda() {
            Some(l) => format!("{{ mode = \"fixed\", value = {l:?} }}"),
            None => format!(
                "{{ mode = \"adaptive\", min = {:?}, max = {:?}, rate = 80.0, initial = {:?} }}",
                self.lambda_min, self.lambda_max, self.lambda_initial
            ),
        };
        format!(
            r#"# pursuit paper: {label}, T = {t} s
[robot]
preset = "kr30-3-transport"

[target]
position = ["{x}", "{y}", "{z}"]

[initial]
offset = [0.0, 0.0, 0.8]

[controller]
xi = {xi:?}
period = 0.0
lambda = {lambda}

[drive]
model = "servo2"
T = {t:?}
zeta = {zeta:?}

[limits]
# The paper models no joint limits; the program's excursions beyond the KR 30-3's real
# speed limits are counted in limit_violations.
enforce = false

[sim]
duration = 6.0
step = 0.0002
trace_every = 0.001
"#,
            label = self.label(),
            t = self.drive_t,
            zeta = self.drive_zeta,
            xi = XI,
            x = TARGET_LAW[0],
            y = TARGET_LAW[1],
            z = TARGET_LAW[2],
        )
    }
}

/// The cases of the study, in the paper's order.
pub fn cases() -> Vec<PaperCase> {
    let case =
        |t: f64, mode: &'static str, lo: f64, hi: f64, l0: f64, fig: Option<u32>| PaperCase {
            drive_t: t,
            drive_zeta: 0.55,
            lambda_mode: mode,
            lambda_min: lo,
            lambda_max: hi,
            lambda_initial: l0,
            figure: fig,
        };
    vec![
        case(0.018, "min", 3.0, 3.0, 3.0, Some(2)),
        case(0.018, "nominal", 12.0, 12.0, 12.0, Some(3)),
        case(0.018, "max", 21.0, 21.0, 21.0, Some(4)),
        case(0.018, "adaptive", 3.0, 21.0, 12.0, Some(5)),
        case(0.036, "min", 3.0, 3.0, 3.0, Some(6)),
        case(0.036, "nominal", 7.0, 7.0, 7.0, Some(7)),
        case(0.036, "max", 11.0, 11.0, 11.0, Some(8)),
        case(0.036, "adaptive", 3.0, 11.0, 7.0, Some(9)),
        case(0.036, "fixed", 21.0, 21.0, 21.0, None),
    ]
}

/// The discrete controllers the report shows beside the paper's continuous model: KUKA RSI's
/// 4 ms and 12 ms with one period of latency, both hold modes.
pub const DISCRETE_CONTROLLERS: [(f64, usize); 2] = [(0.004, 1), (0.012, 1)];

/// λcrit of one discrete controller (`docs/stability.md` §3).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DiscreteEdge {
    /// Controller period `[s]`.
    pub period_s: f64,
    /// Delay `[periods]`.
    pub delay: usize,
    /// What is held between ticks.
    pub hold: Hold,
    /// Critical λ `[1/s]`.
    pub lambda_crit: f64,
}

/// The linear analysis of one drive of the study beside the paper's choice of λmax.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StabilityRow {
    /// Drive time constant `[s]`.
    #[serde(rename = "drive_T")]
    pub drive_t: f64,
    /// Drive damping.
    pub drive_zeta: f64,
    /// The paper's λmax for this drive (by trial) `[1/s]`.
    pub paper_lambda_max: f64,
    /// Predicted critical λ of the paper's (continuous) model `[1/s]`.
    pub lambda_crit: f64,
    /// Damping ratio of the least damped closed-loop pair at the paper's λmax (negative when
    /// unstable).
    pub damping_at_paper_max: f64,
    /// Informative: λcrit of RSI-like discrete controllers ([`DISCRETE_CONTROLLERS`]).
    pub discrete: Vec<DiscreteEdge>,
}

/// The predicted stability edge for each drive of the study (ξ = 0.8), beside the paper's λmax.
pub fn stability_table() -> Result<Vec<StabilityRow>, StabilityError> {
    let mut rows: Vec<StabilityRow> = Vec::new();
    for c in cases().iter().filter(|c| c.lambda_mode == "adaptive") {
        let cont = LoopParams::continuous(c.drive_t, c.drive_zeta, XI);
        let mut discrete = Vec::new();
        for (period, delay) in DISCRETE_CONTROLLERS {
            for hold in [Hold::Acceleration, Hold::Position] {
                let p = LoopParams {
                    timing: Timing::Discrete(Sampling {
                        period,
                        delay,
                        hold,
                    }),
                    ..cont.clone()
                };
                discrete.push(DiscreteEdge {
                    period_s: period,
                    delay,
                    hold,
                    lambda_crit: critical_lambda(&p)?.lambda,
                });
            }
        }
        rows.push(StabilityRow {
            drive_t: c.drive_t,
            drive_zeta: c.drive_zeta,
            paper_lambda_max: c.lambda_max,
            lambda_crit: critical_lambda(&cont)?.lambda,
            damping_at_paper_max: least_damping(&cont, c.lambda_max)?.damping,
            discrete,
        });
    }
    Ok(rows)
}

/// The reference link's damping ξ of the study.
pub const XI: f64 = 0.8;

/// λcrit of the row's discrete controller `(period, delay, hold)`, if in the table.
pub fn discrete_crit(row: &StabilityRow, period: f64, delay: usize, hold: Hold) -> Option<f64> {
    row.discrete
        .iter()
        .find(|d| d.period_s == period && d.delay == delay && d.hold == hold)
        .map(|d| d.lambda_crit)
}

/// A case with its result.
#[derive(Debug, Clone, Serialize)]
pub struct CaseResult {
    /// The case.
    #[serde(flatten)]
    pub case: PaperCase,
    /// Its metrics.
    #[serde(flatten)]
    pub summary: Summary,
    /// Decimated series for plots.
    #[serde(skip)]
    pub series: PlotSeries,
}

/// Errors of the study.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PaperError {
    /// A case's scenario did not resolve (a bug: the scenarios are embedded).
    #[error("case {case}: {message}")]
    Case {
        /// Case slug.
        case: String,
        /// What went wrong.
        message: String,
    },
    /// Writing outputs.
    #[error(transparent)]
    Run(#[from] RunError),
}

impl From<OutputError> for PaperError {
    fn from(e: OutputError) -> Self {
        PaperError::Run(RunError::Output(e))
    }
}

/// How the study's replays are drawn: small and at 12.5 frames per second, so that the nine
/// replays add little to the study's time.
pub fn paper_replay_options() -> ReplayOptions {
    ReplayOptions {
        width: 480,
        height: 360,
        fps: 12.5,
        ..ReplayOptions::default()
    }
}

fn run_case(case: &PaperCase, dir: &Path) -> Result<CaseResult, PaperError> {
    let text = case.scenario_toml();
    let scenario = Scenario::from_str(
        &text,
        &format!("<paper {}>", case.slug()),
        &case.slug(),
        &LoadOptions {
            base_dir: PathBuf::new(),
        },
    )
    .map_err(|e| PaperError::Case {
        case: case.slug(),
        message: e.to_string(),
    })?;
    let case_dir = dir.join("cases").join(case.slug());
    std::fs::create_dir_all(&case_dir).map_err(|e| OutputError::Io {
        path: case_dir.display().to_string(),
        source: e,
    })?;
    std::fs::write(case_dir.join("scenario.toml"), &text).map_err(|e| OutputError::Io {
        path: case_dir.display().to_string(),
        source: e,
    })?;
    let mut trace = CsvTrace::create(&case_dir.join("trace.csv"))?;
    let summary = crate::sim::run(&scenario, &mut trace).map_err(RunError::from)?;
    write_json(&case_dir.join("summary.json"), &summary)?;
    // The replay, beside the case's plot (drawn here, on the case's thread).
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots).map_err(|e| OutputError::Io {
        path: plots.display().to_string(),
        source: e,
    })?;
    let opts = ReplayOptions {
        title: format!("{}, T = {} s", case.label(), case.drive_t),
        ..paper_replay_options()
    };
    Replay::new(&scenario.model, &trace.replay.samples(), &opts)
        .and_then(|r| r.write_gif(&plots.join(format!("{}_replay.gif", case.slug()))))
        .map_err(RunError::from)?;
    Ok(CaseResult {
        case: case.clone(),
        summary,
        series: trace.series,
    })
}

/// Run every case (on up to two threads; results in case order), calling `progress` with a
/// line per finished case.
pub fn run_study(
    dir: &Path,
    progress: &(dyn Fn(&CaseResult) + Sync),
) -> Result<Vec<CaseResult>, PaperError> {
    std::fs::create_dir_all(dir).map_err(|e| OutputError::Io {
        path: dir.display().to_string(),
        source: e,
    })?;
    let all = cases();
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, 2);
    let mut slots: Vec<Option<Result<CaseResult, PaperError>>> =
        (0..all.len()).map(|_| None).collect();
    std::thread::scope(|s| {
        let chunks: Vec<Vec<(usize, &PaperCase)>> = (0..threads)
            .map(|k| {
                all.iter()
                    .enumerate()
                    .filter(|(i, _)| i % threads == k)
                    .collect()
            })
            .collect();
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|chunk| {
                s.spawn(move || {
                    chunk
                        .into_iter()
                        .map(|(i, c)| {
                            let r = run_case(c, dir);
                            if let Ok(r) = &r {
                                progress(r);
                            }
                            (i, r)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            // A panicking case thread is a bug; report it as a case error rather than abort.
            if let Ok(results) = h.join() {
                for (i, r) in results {
                    slots[i] = Some(r);
                }
            }
        }
    });
    let mut results = Vec::new();
    for (i, slot) in slots.into_iter().enumerate() {
        match slot {
            Some(r) => results.push(r?),
            None => {
                return Err(PaperError::Case {
                    case: all[i].slug(),
                    message: "the case's thread panicked".into(),
                })
            }
        }
    }
    write_outputs(dir, &results)?;
    Ok(results)
}

#[derive(Serialize)]
struct StudySummary<'a> {
    cases: &'a [CaseResult],
    /// The linear analysis beside the paper's λmax (`null` if it failed).
    stability: Option<Vec<StabilityRow>>,
}

fn write_outputs(dir: &Path, results: &[CaseResult]) -> Result<(), PaperError> {
    write_json(
        &dir.join("summary.json"),
        &StudySummary {
            cases: results,
            stability: stability_table().ok(),
        },
    )?;
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots).map_err(|e| OutputError::Io {
        path: plots.display().to_string(),
        source: e,
    })?;
    for r in results {
        let fig = r
            .case
            .figure
            .map_or(String::new(), |f| format!("Fig. {f}: "));
        let title = format!("{fig}{}, T = {} s", r.case.label(), r.case.drive_t);
        write_two_panel(
            &plots.join(r.case.slug()),
            &title,
            &LineChart {
                title: "(a) |e(t)|".into(),
                x_label: "t [s]".into(),
                y_label: "|e| [m]".into(),
                series: vec![Series {
                    label: String::new(),
                    points: &r.series.e,
                }],
                y_range: None,
            },
            &LineChart {
                title: "(b) φ(t)".into(),
                x_label: "t [s]".into(),
                y_label: "φ [deg]".into(),
                series: vec![Series {
                    label: String::new(),
                    points: &r.series.phi,
                }],
                y_range: None,
            },
        )
        .map_err(OutputError::from)?;
    }
    for t in [0.018, 0.036] {
        let group: Vec<&CaseResult> = results
            .iter()
            .filter(|r| r.case.drive_t == t && r.case.lambda_mode != "fixed")
            .collect();
        let overlay = |name: &str,
                       y: &str,
                       pick: &dyn Fn(&CaseResult) -> &[(f64, f64)],
                       y_range: Option<(f64, f64)>|
         -> Result<(), PaperError> {
            write_line_chart(
                &plots.join(format!("overlay_T{:03.0}_{name}", t * 1000.0)),
                &LineChart {
                    title: format!("T = {t} s: {y}, all cases"),
                    x_label: "t [s]".into(),
                    y_label: y.into(),
                    series: group
                        .iter()
                        .map(|r| Series {
                            label: r.case.label(),
                            points: pick(r),
                        })
                        .collect(),
                    y_range,
                },
            )
            .map_err(OutputError::from)?;
            Ok(())
        };
        overlay("error", "|e| [m]", &|r| &r.series.e, None)?;
        overlay("phi", "φ [deg]", &|r| &r.series.phi, None)?;
        overlay("lambda", "λ [1/s]", &|r| &r.series.lambda, None)?;
    }
    std::fs::write(dir.join("report.md"), report(results)).map_err(|e| OutputError::Io {
        path: dir.join("report.md").display().to_string(),
        source: e,
    })?;
    Ok(())
}

fn find<'a>(results: &'a [CaseResult], t: f64, mode: &str) -> Option<&'a CaseResult> {
    results
        .iter()
        .find(|r| r.case.drive_t == t && r.case.lambda_mode == mode)
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("never".into(), |v| format!("{v:.digits$}"))
}

/// The report's section on the predicted stability edge.
fn stability_section(table: &Result<Vec<StabilityRow>, StabilityError>) -> String {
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
fn metrics_table(results: &[CaseResult]) -> String {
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
fn yes(b: bool) -> &'static str {
    if b {
        "**reproduced**"
    } else {
        "**not reproduced**"
    }
}

/// Conclusion 1: λ steers the pursuit; the tuning keeps λ0's speed with a more monotone φ.
fn conclusion_1(results: &[CaseResult]) -> String {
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
fn conclusion_2(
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
fn replay_section(results: &[CaseResult]) -> String {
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
