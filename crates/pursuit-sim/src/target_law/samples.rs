//! Sampled targets: a CSV of `t,x,y,z[,roll,pitch,yaw]` read strictly (line numbers in
//! errors) and interpolated by a C² cubic spline (hand-written: the spline's derivatives feed
//! the law's feed-forward, and evaluation must not allocate).

#[allow(unused_imports)]
use super::*;

// ------------------------------------------------------------------------------------------------
// Sample laws
// ------------------------------------------------------------------------------------------------

/// A law given by timestamped samples through a natural cubic spline; built by
/// [`TargetLaw::from_csv_str`] or [`TargetLaw::from_csv_file`].
#[derive(Debug, Clone)]
pub struct SampleLaw {
    pub(super) knots: Vec<f64>,
    pub(super) position: [Spline; 3],
    /// Unwrapped roll, pitch, yaw.
    pub(super) rpy: Option<[Spline; 3]>,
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

    pub(super) fn sample(&self, t: f64) -> TargetState {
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
        let xyz = [0, 1, 2].map(|c| self.position[c].eval(at));
        let rpy = self.rpy.as_ref().map(|r| [0, 1, 2].map(|c| r[c].eval(at)));
        state_from_jets(xyz, rpy)
    }
}

#[derive(Debug, Clone, Copy)]
pub(super) enum Locate {
    Before,
    After,
    /// Segment index and `τ = t − t_i`.
    In(usize, f64),
}

/// Natural cubic spline of one coordinate: on segment i, `s(τ) = a + bτ + cτ² + dτ³`,
/// `τ = t − t_i`.
#[derive(Debug, Clone)]
pub(super) struct Spline {
    pub(super) segments: Vec<[f64; 4]>,
    pub(super) first: f64,
    pub(super) last: f64,
}

impl Spline {
    /// Natural cubic spline through `(t_i, y_i)`; `t` strictly increasing, `len ≥ 2`
    /// (guaranteed by the caller). Second derivatives `M_i` from the tridiagonal system
    /// `h_{i−1} M_{i−1} + 2(h_{i−1} + h_i) M_i + h_i M_{i+1} = 6(Δ_i − Δ_{i−1})`,
    /// `Δ_i = (y_{i+1} − y_i)/h_i`, `M_0 = M_n = 0`, solved by the Thomas algorithm.
    pub(super) fn natural(t: &[f64], y: &[f64]) -> Spline {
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

    pub(super) fn eval(&self, at: Locate) -> Jet {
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
pub(super) fn unwrap_angles(angles: &mut [f64]) {
    for i in 1..angles.len() {
        let d = angles[i] - angles[i - 1];
        angles[i] -= TAU * (d / TAU).round();
    }
}

/// 1-based line numbers of CSV records from the byte offsets where the reader started them
/// (skipping the line ends, blank lines and `#` comment lines the reader passed over first).
/// Offsets must be non-decreasing; counting is incremental (linear in the file).
pub(super) struct LineCounter<'a> {
    pub(super) bytes: &'a [u8],
    pub(super) pos: usize,
    pub(super) line: usize,
}

impl<'a> LineCounter<'a> {
    pub(super) fn new(text: &'a str) -> LineCounter<'a> {
        LineCounter {
            bytes: text.as_bytes(),
            pos: 0,
            line: 1,
        }
    }

    pub(super) fn line_at(&mut self, byte: usize) -> usize {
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

    pub(super) fn record_line(&mut self, record: &csv::StringRecord) -> usize {
        self.line_at(record.position().map_or(0, |p| p.byte() as usize))
    }
}

pub(super) const COLUMNS: [&str; 7] = ["t", "x", "y", "z", "roll", "pitch", "yaw"];

/// A problem of the CSV file at a line.
type CsvErr = (usize, CsvProblem);

/// The reader's error at the line where it happened.
fn malformed(e: csv::Error, lines: &mut LineCounter) -> CsvErr {
    let line = e.position().map_or(1, |p| lines.line_at(p.byte() as usize));
    (
        line,
        CsvProblem::Malformed {
            message: e.to_string(),
        },
    )
}

fn blank(r: &csv::StringRecord) -> bool {
    r.iter().all(|f| f.is_empty())
}

/// The header (the first non-blank record) and its line.
fn header(
    records: &mut impl Iterator<Item = csv::Result<csv::StringRecord>>,
    lines: &mut LineCounter,
) -> Result<(csv::StringRecord, usize), CsvErr> {
    loop {
        match records.next() {
            None => return Err((1, CsvProblem::Empty)),
            Some(r) => {
                let r = r.map_err(|e| malformed(e, lines))?;
                if !blank(&r) {
                    let line = lines.record_line(&r);
                    return Ok((r, line));
                }
            }
        }
    }
}

/// The columns of the header: `fields[k]` = field index of `COLUMNS[k]` for the `wanted`
/// first columns (4, or 7 with roll, pitch, yaw), and whether the orientation is given.
fn columns_of(
    header: &csv::StringRecord,
    header_line: usize,
) -> Result<([usize; 7], usize, bool), CsvErr> {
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
    Ok((fields, wanted, has_rpy))
}

/// The value `raw` of column `k` on `line`: a finite number within the column's limit; a time
/// after the `previous` one by at least the minimum spacing.
fn value(raw: &str, k: usize, line: usize, previous: Option<f64>) -> Result<f64, CsvErr> {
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
    if let (0, Some(previous)) = (k, previous) {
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
    Ok(value)
}

/// The samples: one column per wanted field, the line of each row, the last row's line.
struct Rows {
    columns: Vec<Vec<f64>>,
    row_lines: Vec<usize>,
    last_line: usize,
}

/// The rows after the header.
fn rows(
    records: impl Iterator<Item = csv::Result<csv::StringRecord>>,
    lines: &mut LineCounter,
    header: &csv::StringRecord,
    header_line: usize,
    fields: &[usize],
) -> Result<Rows, CsvErr> {
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); fields.len()];
    let mut row_lines: Vec<usize> = Vec::new();
    let mut last_line = header_line;
    for record in records {
        let record = record.map_err(|e| malformed(e, lines))?;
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
        for (k, &field) in fields.iter().enumerate() {
            let raw = record.get(field).unwrap_or("");
            let v = value(raw, k, line, columns[0].last().copied())?;
            if k == 0 {
                row_lines.push(line);
            }
            columns[k].push(v);
        }
    }
    Ok(Rows {
        columns,
        row_lines,
        last_line,
    })
}

/// The derivatives of the splines at every sample within physical bounds.
fn check_derivatives(
    knots: &[f64],
    splines: &[&Spline],
    row_lines: &[usize],
    last_line: usize,
) -> Result<(), CsvErr> {
    let [v_max, a_max, w_max, dw_max] = MAX_SAMPLE_DERIVATIVES;
    const NAMES: [[&str; 2]; 6] = [
        ["velocity of x, m/s", "acceleration of x, m/s²"],
        ["velocity of y, m/s", "acceleration of y, m/s²"],
        ["velocity of z, m/s", "acceleration of z, m/s²"],
        ["rate of roll, rad/s", "acceleration of roll, rad/s²"],
        ["rate of pitch, rad/s", "acceleration of pitch, rad/s²"],
        ["rate of yaw, rad/s", "acceleration of yaw, rad/s²"],
    ];
    for (c, sp) in splines.iter().enumerate() {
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
    Ok(())
}

pub(super) fn parse_csv(text: &str) -> Result<SampleLaw, (usize, CsvProblem)> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    // The reader's own line numbers drift over blank lines, comments and CRLF; lines are
    // counted here from the byte offset where it started reading a record.
    let mut lines = LineCounter::new(text);
    let mut records = reader.records();
    let (header, header_line) = header(&mut records, &mut lines)?;
    let (fields, wanted, has_rpy) = columns_of(&header, header_line)?;
    let Rows {
        mut columns,
        row_lines,
        last_line,
    } = rows(records, &mut lines, &header, header_line, &fields[..wanted])?;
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
    let splines: Vec<&Spline> = position.iter().chain(rpy.iter().flatten()).collect();
    check_derivatives(&knots, &splines, &row_lines, last_line)?;
    Ok(SampleLaw {
        knots,
        position,
        rpy,
    })
}
