//! The replay track: joint samples of a run, or read back from trace.csv, an `rsi --log` CSV or
//! `pursuit live` command lines.

#[allow(unused_imports)]
use super::*;

/// One instant of a replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplaySample {
    /// Time `[s]`.
    pub t: f64,
    /// Joint positions `[rad]` (first n).
    pub q: [f64; MAX_DOF],
    /// Target position `[m]`, if known.
    pub target: Option<Vector3<f64>>,
    /// Target orientation (pose tasks), if known.
    pub target_orientation: Option<Rotation3<f64>>,
    /// Position error |e| `[m]`, if known.
    pub e_norm: Option<f64>,
    /// Smallest singular value of the task Jacobian, if known.
    pub sigma_min: Option<f64>,
}

/// A decimated series of [`ReplaySample`]s with bounded memory: every sample is kept until
/// `2·max_samples`, then every other one and the stride doubles (as the plot series do); the
/// latest sample is always kept.
#[derive(Debug, Clone)]
pub struct ReplayTrack {
    pub(super) nq: usize,
    pub(super) samples: Vec<ReplaySample>,
    pub(super) tail: Option<ReplaySample>,
    pub(super) every: usize,
    pub(super) count: usize,
    pub(super) max_samples: usize,
}

impl ReplayTrack {
    /// An empty track for `nq` joints keeping about `max_samples` samples.
    pub fn new(nq: usize, max_samples: usize) -> ReplayTrack {
        ReplayTrack {
            nq,
            samples: Vec::new(),
            tail: None,
            every: 1,
            count: 0,
            max_samples: max_samples.max(10),
        }
    }

    /// Number of joints.
    pub fn nq(&self) -> usize {
        self.nq
    }

    /// Start over for `nq` joints.
    pub fn reset(&mut self, nq: usize) {
        *self = ReplayTrack::new(nq, self.max_samples);
    }

    /// Add the next sample (times nondecreasing).
    pub fn push(&mut self, s: ReplaySample) {
        if self.count.is_multiple_of(self.every) {
            self.samples.push(s);
            self.tail = None;
            if self.samples.len() >= 2 * self.max_samples {
                self.tail = self.samples.last().copied();
                self.samples = self.samples.iter().step_by(2).copied().collect();
                self.every *= 2;
            }
        } else {
            self.tail = Some(s);
        }
        self.count += 1;
    }

    /// The kept samples, the latest included.
    pub fn samples(&self) -> Vec<ReplaySample> {
        let mut v = self.samples.clone();
        v.extend(self.tail);
        v
    }

    /// Read a recorded run: the `trace.csv` of `pursuit run` (columns `t`, `q1..qn` in rad,
    /// optionally `e_norm` and `target_x..z`) or a `pursuit rsi --log` CSV (`t_s`, `a1..a6` in
    /// degrees, `error_m`), told apart by the header. `nq` is the robot's joint count. Times
    /// that restart (a new RSI run in the same log) continue from the previous run's end.
    pub fn from_log_file(path: &Path, nq: usize) -> Result<ReplayTrack, ReplayError> {
        let text = std::fs::read(path).map_err(io_err(path))?;
        let source = path.display().to_string();
        if text.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'{') {
            return ReplayTrack::from_json_lines(&text, &source, nq);
        }
        ReplayTrack::from_log_reader(text.as_slice(), &source, nq)
    }

    /// The joint commands `pursuit live` writes (one JSON object a line, with `t` `[s]` and
    /// `q` `[rad]`; docs/live.md): the commanded motion, without a target.
    pub fn from_json_lines(
        text: &[u8],
        source: &str,
        nq: usize,
    ) -> Result<ReplayTrack, ReplayError> {
        let err = |line: u64, message: String| ReplayError::Log {
            path: source.to_string(),
            line,
            message,
        };
        let mut track = ReplayTrack::new(nq, 4000);
        let mut last_t = f64::NEG_INFINITY;
        for (k, raw) in text.split(|&b| b == b'\n').enumerate() {
            let line = k as u64 + 1;
            if raw.trim_ascii().is_empty() {
                continue;
            }
            let v: serde_json::Value = serde_json::from_slice(raw)
                .map_err(|e| err(line, format!("not a JSON line of pursuit live: {e}")))?;
            let t = v["t"]
                .as_f64()
                .filter(|t| t.is_finite())
                .ok_or_else(|| err(line, "no finite number \"t\"".into()))?;
            if t < last_t {
                return Err(err(
                    line,
                    format!("time {t} s is before the previous line's {last_t} s"),
                ));
            }
            last_t = t;
            let qs = v["q"]
                .as_array()
                .ok_or_else(|| err(line, "no array \"q\"".into()))?;
            if qs.len() != nq {
                return Err(err(
                    line,
                    format!(
                        "\"q\" has {} values but the robot has {nq} joints",
                        qs.len()
                    ),
                ));
            }
            let mut q = [0.0; MAX_DOF];
            for (i, x) in qs.iter().enumerate() {
                q[i] = x
                    .as_f64()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| err(line, format!("\"q\"[{i}]: not a finite number")))?;
            }
            track.push(ReplaySample {
                t,
                q,
                target: None,
                target_orientation: None,
                e_norm: None,
                sigma_min: None,
            });
        }
        if track.count == 0 {
            return Err(err(1, "no JSON lines".into()));
        }
        Ok(track)
    }

    /// [`ReplayTrack::from_log_file`] on any reader; `source` names it in errors.
    pub fn from_log_reader(
        reader: impl std::io::Read,
        source: &str,
        nq: usize,
    ) -> Result<ReplayTrack, ReplayError> {
        let err = |line: u64, message: String| log_err(source, line, message);
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(false)
            .from_reader(reader);
        let header: Vec<String> = rdr
            .headers()
            .map_err(|e| err(1, format!("cannot read the header: {e}")))?
            .iter()
            .map(|s| s.trim().to_string())
            .collect();
        let cols = LogColumns::of(&header, nq, source)?;
        let mut track = ReplayTrack::new(nq, 4000);
        let mut record = csv::StringRecord::new();
        let mut clock = LogClock {
            last_raw: f64::NEG_INFINITY,
            offset: 0.0,
            last_t: f64::NEG_INFINITY,
        };
        loop {
            match rdr.read_record(&mut record) {
                Ok(false) => break,
                Ok(true) => {}
                Err(e) => {
                    let line = e.position().map_or(0, |p| p.line());
                    return Err(err(line, e.to_string()));
                }
            }
            let row = Row {
                record: &record,
                header: &header,
                line: record.position().map_or(0, |p| p.line()),
                source,
            };
            track.push(row.sample(&cols, &mut clock)?);
        }
        if track.count == 0 {
            return Err(err(2, "no rows after the header".into()));
        }
        Ok(track)
    }
}

/// An error of the log `source` at `line`.
fn log_err(source: &str, line: u64, message: String) -> ReplayError {
    ReplayError::Log {
        path: source.to_string(),
        line,
        message,
    }
}

/// The columns of a recorded run (0-based).
struct LogColumns {
    time: usize,
    q: Vec<usize>,
    /// An RSI log: axes in degrees, a new run's clock restarts.
    degrees: bool,
    e_norm: Option<usize>,
    target: Option<[usize; 3]>,
    sigma_min: Option<usize>,
}

impl LogColumns {
    /// The columns of a `pursuit rsi --log` CSV or a `pursuit run` trace.csv, for a robot of
    /// `nq` joints.
    fn of(header: &[String], nq: usize, source: &str) -> Result<LogColumns, ReplayError> {
        let err = |message: String| log_err(source, 1, message);
        let col = |name: &str| header.iter().position(|h| h == name);
        let sigma_min = col("sigma_min");
        let (time, q, degrees, e_norm, target) =
            if col("ipoc").is_some() && col("t_s").is_some() && col("a1").is_some() {
                // pursuit rsi --log
                let q: Option<Vec<usize>> = (1..=6).map(|i| col(&format!("a{i}"))).collect();
                let q = q.ok_or_else(|| err("an RSI log needs the columns a1..a6".into()))?;
                if nq != 6 {
                    return Err(err(format!(
                        "an RSI log has six axes (a1..a6) but the robot has {nq} joints"
                    )));
                }
                (col("t_s"), q, true, col("error_m"), None)
            } else if col("t").is_some() && col("q1").is_some() {
                // pursuit run: trace.csv
                let mut n = 0;
                while col(&format!("q{}", n + 1)).is_some() {
                    n += 1;
                }
                if n != nq {
                    return Err(err(format!(
                        "the trace has joint columns q1..q{n} but the robot has {nq} joints"
                    )));
                }
                let q: Vec<usize> = (1..=n).filter_map(|i| col(&format!("q{i}"))).collect();
                let target = match (col("target_x"), col("target_y"), col("target_z")) {
                    (Some(x), Some(y), Some(z)) => Some([x, y, z]),
                    _ => None,
                };
                (col("t"), q, false, col("e_norm"), target)
            } else {
                return Err(err(
                    "not a recorded run: expected the header of a pursuit run trace.csv (t, \
                     q1..qn, ...) or of a pursuit rsi --log CSV (ipoc, t_s, ..., a1..a6, ...)"
                        .into(),
                ));
            };
        Ok(LogColumns {
            time: time.unwrap_or(0),
            q,
            degrees,
            e_norm,
            target,
            sigma_min,
        })
    }
}

/// The time of the rows so far: the last time as written, the offset of the current RSI run
/// and the last time on the track `[s]`.
struct LogClock {
    last_raw: f64,
    offset: f64,
    last_t: f64,
}

/// One row of a recorded run.
struct Row<'a> {
    record: &'a csv::StringRecord,
    header: &'a [String],
    line: u64,
    source: &'a str,
}

impl Row<'_> {
    /// Column `i`: a finite number; empty or (unless `required`) not finite: `None`.
    fn number(&self, i: usize, required: bool) -> Result<Option<f64>, ReplayError> {
        let s = self.record.get(i).unwrap_or("").trim();
        if s.is_empty() {
            return if required {
                Err(log_err(
                    self.source,
                    self.line,
                    format!("column '{}' is empty", self.header[i]),
                ))
            } else {
                Ok(None)
            };
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            Ok(_) if !required => Ok(None),
            _ => Err(log_err(
                self.source,
                self.line,
                format!("column '{}': '{s}' is not a finite number", self.header[i]),
            )),
        }
    }

    /// The row's sample (times non-decreasing; an RSI log's new run continues the clock).
    fn sample(&self, cols: &LogColumns, clock: &mut LogClock) -> Result<ReplaySample, ReplayError> {
        let raw = self.number(cols.time, true)?.unwrap_or(0.0);
        if raw < clock.last_raw {
            if cols.degrees {
                // a new RSI run: its clock restarts
                clock.offset = clock.last_t;
            } else {
                return Err(log_err(
                    self.source,
                    self.line,
                    format!(
                        "time {raw} s is before the previous row's {} s",
                        clock.last_raw
                    ),
                ));
            }
        }
        clock.last_raw = raw;
        let t = (raw + clock.offset).max(clock.last_t);
        clock.last_t = t;
        let mut q = [0.0; MAX_DOF];
        for (k, &c) in cols.q.iter().enumerate() {
            let v = self.number(c, true)?.unwrap_or(0.0);
            q[k] = if cols.degrees { v.to_radians() } else { v };
        }
        let target = match cols.target {
            Some([x, y, z]) => match (
                self.number(x, false)?,
                self.number(y, false)?,
                self.number(z, false)?,
            ) {
                (Some(x), Some(y), Some(z)) => Some(Vector3::new(x, y, z)),
                _ => None,
            },
            None => None,
        };
        let e_norm = match cols.e_norm {
            Some(c) => self.number(c, false)?,
            None => None,
        };
        let sigma_min = match cols.sigma_min {
            Some(c) => self.number(c, false)?,
            None => None,
        };
        Ok(ReplaySample {
            t,
            q,
            target,
            target_orientation: None,
            e_norm,
            sigma_min,
        })
    }
}
