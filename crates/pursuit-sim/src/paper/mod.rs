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

mod report;

pub use report::*;
