//! `pursuit paper`: the paper's study (Stebulyanin & Sinitsyn 2011, §4) with embedded defaults.
//!
//! KR 30-3 transport axes, target law (9), the tool 0.8 m above the target's start, ξ = 0.8,
//! λ ∈ [3, 21], |λ̇| ≤ 80, λ0 = 12, drives T = 0.018 s, ζ = 0.55 (Figs. 2–5); T = 0.036 s with
//! λmax = 11, λ0 = 7 (Figs. 6–9); and T = 0.036 s with λ = 21 fixed, to show why the paper
//! lowered λmax.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

use pursuit_core::stability::{
    critical_lambda, least_damping, Hold, LoopParams, Sampling, StabilityError, Timing,
};
use serde::Serialize;

use crate::output::{write_json, CsvTrace, OutputError, PlotSeries, RunError};
use crate::plot::{write_line_chart, write_two_panel, LineChart, Series};
use crate::replay::{Replay, ReplayOptions, ReplaySample};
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
    stability_cached().clone()
}

/// [`stability_table`], computed once per process (summary.json, report.md and `pursuit
/// paper`'s lines all show it).
fn stability_cached() -> &'static Result<Vec<StabilityRow>, StabilityError> {
    static TABLE: OnceLock<Result<Vec<StabilityRow>, StabilityError>> = OnceLock::new();
    TABLE.get_or_init(compute_stability_table)
}

fn compute_stability_table() -> Result<Vec<StabilityRow>, StabilityError> {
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

/// A case simulated: its result, its scenario and the replay's samples.
struct Simulated {
    result: CaseResult,
    scenario: Scenario,
    samples: Vec<ReplaySample>,
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Simulate one case: writes `cases/<case>/` (scenario.toml, trace.csv, summary.json).
fn simulate_case(case: &PaperCase, dir: &Path) -> Result<Simulated, PaperError> {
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
    std::fs::create_dir_all(&case_dir).map_err(io_error(&case_dir))?;
    std::fs::write(case_dir.join("scenario.toml"), &text).map_err(io_error(&case_dir))?;
    let mut trace = CsvTrace::create(&case_dir.join("trace.csv"))?;
    let summary = crate::sim::run(&scenario, &mut trace).map_err(RunError::from)?;
    write_json(&case_dir.join("summary.json"), &summary)?;
    Ok(Simulated {
        samples: trace.replay.samples(),
        result: CaseResult {
            case: case.clone(),
            summary,
            series: trace.series,
        },
        scenario,
    })
}

/// The replay of one case: `plots/<case>_replay.gif`.
fn write_case_replay(
    case: &PaperCase,
    scenario: &Scenario,
    samples: &[ReplaySample],
    plots: &Path,
) -> Result<(), PaperError> {
    let opts = ReplayOptions {
        title: format!("{}, T = {} s", case.label(), case.drive_t),
        ..paper_replay_options()
    };
    Replay::new(&scenario.model, samples, &opts)
        .and_then(|r| r.write_gif(&plots.join(format!("{}_replay.gif", case.slug()))))
        .map_err(RunError::from)?;
    Ok(())
}

/// `f`, with a panic (a bug) reported as an error of `case` rather than taking the study down.
fn guarded<T>(
    case: &PaperCase,
    f: impl FnOnce() -> Result<T, PaperError>,
) -> Result<T, PaperError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|_| {
        Err(PaperError::Case {
            case: case.slug(),
            message: "the case's thread panicked".into(),
        })
    })
}

/// Errors of the study's tasks, kept by the order of the sequential study (cases in order,
/// then the plots) so that the error reported does not depend on the threads' timing.
struct Failures(Mutex<Vec<(usize, PaperError)>>);

impl Failures {
    fn keep(&self, order: usize, r: Result<(), PaperError>) {
        if let Err(e) = r {
            self.0
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push((order, e));
        }
    }

    fn first(self) -> Option<PaperError> {
        let mut v = self.0.into_inner().unwrap_or_else(|p| p.into_inner());
        v.sort_by_key(|(order, _)| *order);
        v.into_iter().next().map(|(_, e)| e)
    }
}

/// The drives of the overlays, each overlaid case's group.
const OVERLAY_DRIVES: [f64; 2] = [0.018, 0.036];

fn overlay_group(c: &PaperCase) -> Option<usize> {
    if c.lambda_mode == "fixed" {
        return None;
    }
    OVERLAY_DRIVES.iter().position(|&t| t == c.drive_t)
}

/// Run every case, calling `progress` with a line per simulated case (in the order they
/// finish), and write the study's outputs; results in case order.
///
/// Everything runs as tasks on the current rayon pool: the cases' simulations first, each
/// followed by its replay and its plot; a drive's overlays once its cases are simulated;
/// summary.json and report.md at the end. Every file is written by one task, so the outputs do
/// not depend on the threads.
pub fn run_study(
    dir: &Path,
    progress: &(dyn Fn(&CaseResult) + Sync),
) -> Result<Vec<CaseResult>, PaperError> {
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots).map_err(io_error(&plots))?;
    let all = cases();
    let n = all.len();
    let done: Vec<OnceLock<CaseResult>> = (0..n).map(|_| OnceLock::new()).collect();
    let pending: Vec<AtomicUsize> = OVERLAY_DRIVES
        .iter()
        .enumerate()
        .map(|(g, _)| AtomicUsize::new(all.iter().filter(|c| overlay_group(c) == Some(g)).count()))
        .collect();
    let failures = Failures(Mutex::new(Vec::new()));
    {
        let (done, pending, failures, plots) = (&done, &pending, &failures, &plots);
        rayon::scope(|s| {
            // the linear analysis (summary.json, report.md and the caller's lines), beside the cases
            s.spawn(|_| {
                let _ = stability_cached();
            });
            for (i, case) in all.iter().enumerate() {
                s.spawn(move |s| {
                    let sim = match guarded(case, || simulate_case(case, dir)) {
                        Ok(sim) => sim,
                        Err(e) => return failures.keep(i, Err(e)),
                    };
                    progress(&sim.result);
                    let r = done[i].get_or_init(|| sim.result);
                    let (scenario, samples) = (sim.scenario, sim.samples);
                    s.spawn(move |_| {
                        failures.keep(
                            i,
                            guarded(case, || write_case_replay(case, &scenario, &samples, plots)),
                        )
                    });
                    s.spawn(move |_| failures.keep(n + i, write_case_plot(r, plots)));
                    if let Some(g) = overlay_group(case) {
                        if pending[g].fetch_sub(1, Ordering::AcqRel) == 1 {
                            let group: Vec<&CaseResult> = done
                                .iter()
                                .filter_map(OnceLock::get)
                                .filter(|r| overlay_group(&r.case) == Some(g))
                                .collect();
                            for (k, which) in Overlay::ALL.into_iter().enumerate() {
                                let group = group.clone();
                                s.spawn(move |_| {
                                    failures.keep(
                                        2 * n + 3 * g + k,
                                        write_overlay(plots, OVERLAY_DRIVES[g], which, &group),
                                    )
                                });
                            }
                        }
                    }
                });
            }
        });
    }
    let mut results = Vec::with_capacity(n);
    let mut missing = None;
    for (i, r) in done.iter().enumerate() {
        match r.get() {
            Some(r) => results.push(r.clone()),
            None => missing = missing.or(Some(i)),
        }
    }
    if let Some(e) = failures.first() {
        return Err(e);
    }
    if let Some(i) = missing {
        return Err(PaperError::Case {
            case: all[i].slug(),
            message: "the case did not finish".into(),
        });
    }
    write_json(
        &dir.join("summary.json"),
        &StudySummary {
            cases: &results,
            stability: stability_table().ok(),
        },
    )?;
    let path = dir.join("report.md");
    std::fs::write(&path, report(&results)).map_err(io_error(&path))?;
    Ok(results)
}

#[derive(Serialize)]
struct StudySummary<'a> {
    cases: &'a [CaseResult],
    /// The linear analysis beside the paper's λmax (`null` if it failed).
    stability: Option<Vec<StabilityRow>>,
}

/// The paper-figure plot of one case: `plots/<case>.svg` and `.png` (|e| above φ).
fn write_case_plot(r: &CaseResult, plots: &Path) -> Result<(), PaperError> {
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
    Ok(())
}

/// The overlays of a drive's cases.
#[derive(Clone, Copy)]
enum Overlay {
    Error,
    Phi,
    Lambda,
}

impl Overlay {
    const ALL: [Overlay; 3] = [Overlay::Error, Overlay::Phi, Overlay::Lambda];
}

/// `plots/overlay_T<T>_<name>.svg` and `.png`: one series of every case of `group`.
fn write_overlay(
    plots: &Path,
    t: f64,
    which: Overlay,
    group: &[&CaseResult],
) -> Result<(), PaperError> {
    let (name, y) = match which {
        Overlay::Error => ("error", "|e| [m]"),
        Overlay::Phi => ("phi", "φ [deg]"),
        Overlay::Lambda => ("lambda", "λ [1/s]"),
    };
    fn pick(which: Overlay, r: &CaseResult) -> &[(f64, f64)] {
        match which {
            Overlay::Error => &r.series.e,
            Overlay::Phi => &r.series.phi,
            Overlay::Lambda => &r.series.lambda,
        }
    }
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
                    points: pick(which, r),
                })
                .collect(),
            y_range: None,
        },
    )
    .map_err(OutputError::from)?;
    Ok(())
}

mod report;

pub use report::*;
