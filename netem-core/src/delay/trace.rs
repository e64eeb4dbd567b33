//! Replay of a measured delay/loss trace.
//!
//! CSV with a header line naming the columns `t_ms,delay_ms` and optionally `loss`
//! (a loss probability in `[0, 1]` at that time; `1` means the link drops everything).
//! Lines starting with `#` and blank lines are skipped. `t_ms` starts at 0 and strictly
//! increases. Each row holds from its `t_ms` until the next row (sample and hold).
//! When looping, the period is the last `t_ms` plus the spacing of the last two rows
//! (or `period_ms` when given); without looping the last row holds forever.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use super::DelaySample;

/// A parsed trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    rows: Vec<Row>,
    period: Option<Duration>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Row {
    t: Duration,
    delay: Duration,
    loss: f64,
}

/// Why a trace could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The file could not be read.
    #[error("trace {path}: {error}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        error: std::io::Error,
    },
    /// The content is malformed.
    #[error("trace {path} line {line}: {msg}")]
    Parse {
        /// File.
        path: String,
        /// 1-based line.
        line: usize,
        /// What is wrong and what is allowed.
        msg: String,
    },
}

impl Trace {
    /// Read and parse a trace file.
    pub fn load(
        path: &Path,
        looping: bool,
        period_ms: Option<f64>,
    ) -> Result<Arc<Self>, TraceError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| TraceError::Io {
            path: name.clone(),
            error,
        })?;
        Self::parse(&text, &name, looping, period_ms).map(Arc::new)
    }

    /// Parse CSV text (`name` is used in errors).
    pub fn parse(
        text: &str,
        name: &str,
        looping: bool,
        period_ms: Option<f64>,
    ) -> Result<Self, TraceError> {
        let err = |line: usize, msg: String| TraceError::Parse {
            path: name.to_string(),
            line,
            msg,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
        let (hl, header) = lines.next().ok_or_else(|| {
            err(
                1,
                "empty trace; expected a header `t_ms,delay_ms[,loss]`".into(),
            )
        })?;
        let cols = Columns::parse(header).map_err(|msg| err(hl + 1, msg))?;
        let mut rows: Vec<Row> = Vec::new();
        for (i, line) in lines {
            let row = cols
                .row(line)
                .and_then(|row| row.follows(rows.last()).map(|()| row))
                .map_err(|msg| err(i + 1, msg))?;
            rows.push(row);
        }
        if rows.is_empty() {
            return Err(err(hl + 1, "the trace has a header but no rows".into()));
        }
        let period = if looping {
            loop_period(&rows, period_ms).map_err(|msg| err(hl + 1, msg))?
        } else {
            None
        };
        Ok(Self { rows, period })
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether the trace has no rows (never true for a parsed trace).
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

/// Positions of the columns in a trace's header.
#[derive(Debug, Clone, Copy)]
struct Columns {
    t: usize,
    delay: usize,
    loss: Option<usize>,
}

impl Columns {
    /// Find the columns in a header line.
    fn parse(header: &str) -> Result<Self, String> {
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        let find = |c: &str| cols.iter().position(|x| *x == c);
        let (Some(t), Some(delay)) = (find("t_ms"), find("delay_ms")) else {
            return Err(format!(
                "header {header:?} must name columns `t_ms` and `delay_ms` (optional `loss`)"
            ));
        };
        Ok(Self {
            t,
            delay,
            loss: find("loss"),
        })
    }

    /// Read one data line into a row whose values are in range.
    fn row(&self, line: &str) -> Result<Row, String> {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |idx: usize, col: &str| -> Result<f64, String> {
            let s = f
                .get(idx)
                .ok_or_else(|| format!("missing column `{col}`"))?;
            s.parse::<f64>()
                .map_err(|_| format!("`{col}` = {s:?} is not a number"))
        };
        let t = num(self.t, "t_ms")?;
        let d = num(self.delay, "delay_ms")?;
        let loss = match self.loss {
            Some(l) => num(l, "loss")?,
            None => 0.0,
        };
        if !(t.is_finite() && t >= 0.0) {
            return Err(format!("`t_ms` = {t} must be ≥ 0"));
        }
        if !(d.is_finite() && (0.0..=3_600_000.0).contains(&d)) {
            return Err(format!("`delay_ms` = {d} must be in 0..=3600000"));
        }
        if !(0.0..=1.0).contains(&loss) {
            return Err(format!("`loss` = {loss} must be in 0..=1"));
        }
        Ok(Row {
            t: Duration::try_from_secs_f64(t / 1e3)
                .map_err(|_| format!("`t_ms` = {t} is too large"))?,
            delay: Duration::from_secs_f64(d / 1e3),
            loss,
        })
    }
}

impl Row {
    /// Check that this row may come after `prev` (`None`: it is the first row).
    fn follows(&self, prev: Option<&Row>) -> Result<(), String> {
        match prev {
            None if !self.t.is_zero() => Err("the first row must have `t_ms` = 0".into()),
            Some(last) if self.t <= last.t => Err("`t_ms` must strictly increase".into()),
            _ => Ok(()),
        }
    }
}

/// The period of a looping trace: `period_ms` when given, else the last `t_ms` plus
/// the spacing of the last two rows (`None` for a single row).
fn loop_period(rows: &[Row], period_ms: Option<f64>) -> Result<Option<Duration>, String> {
    match (period_ms, rows) {
        (Some(ms), [.., last]) => {
            let p = Duration::try_from_secs_f64(ms / 1e3)
                .map_err(|_| format!("`period_ms` = {ms} must be a number of milliseconds ≥ 0"))?;
            if p <= last.t {
                return Err(format!(
                    "`period_ms` must be greater than the last `t_ms` ({:?})",
                    last.t
                ));
            }
            Ok(Some(p))
        }
        (None, [.., prev, last]) => Ok(Some(last.t + (last.t - prev.t))),
        _ => Ok(None),
    }
}

/// Cursor over a trace.
#[derive(Debug)]
pub struct TraceProcess {
    trace: Arc<Trace>,
    idx: usize,
    last_local: Duration,
}

impl TraceProcess {
    /// Start at the first row.
    pub fn new(trace: Arc<Trace>) -> Self {
        Self {
            trace,
            idx: 0,
            last_local: Duration::ZERO,
        }
    }

    /// Delay and loss at `t` since the start.
    pub fn at(&mut self, t: Duration) -> DelaySample {
        let local = match self.trace.period {
            Some(p) => Duration::from_nanos((t.as_nanos() % p.as_nanos()) as u64),
            None => t,
        };
        if local < self.last_local {
            self.idx = 0; // wrapped around
        }
        self.last_local = local;
        let rows = &self.trace.rows;
        while self.idx + 1 < rows.len() && rows[self.idx + 1].t <= local {
            self.idx += 1;
        }
        let r = rows[self.idx];
        DelaySample {
            delay: r.delay,
            loss: r.loss,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CSV: &str = "# measured\nt_ms,delay_ms,loss\n0,100,0\n500,250,0\n1000,120,1\n";

    #[test]
    fn trace_holds_rows_and_loops() {
        let t = Arc::new(Trace::parse(CSV, "x", true, None).unwrap());
        let mut p = TraceProcess::new(t);
        let at = |p: &mut TraceProcess, ms: u64| p.at(Duration::from_millis(ms));
        assert_eq!(at(&mut p, 0).delay, Duration::from_millis(100));
        assert_eq!(at(&mut p, 499).delay, Duration::from_millis(100));
        assert_eq!(at(&mut p, 500).delay, Duration::from_millis(250));
        let s = at(&mut p, 1200);
        assert_eq!((s.delay, s.loss), (Duration::from_millis(120), 1.0));
        // Period 1500 ms: 1600 ms is 100 ms into the second loop.
        assert_eq!(at(&mut p, 1600).delay, Duration::from_millis(100));
        assert_eq!(at(&mut p, 2100).delay, Duration::from_millis(250));
    }

    #[test]
    fn trace_without_loop_holds_last_row() {
        let t = Arc::new(Trace::parse(CSV, "x", false, None).unwrap());
        let mut p = TraceProcess::new(t);
        assert_eq!(
            p.at(Duration::from_secs(100)).delay,
            Duration::from_millis(120)
        );
    }

    #[test]
    fn bad_traces_name_the_problem() {
        let e = Trace::parse("t,d\n0,1\n", "f.csv", true, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("t_ms") && e.contains("delay_ms"), "{e}");
        let e = Trace::parse("t_ms,delay_ms\n0,1\n0,2\n", "f.csv", true, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 3") && e.contains("strictly increase"),
            "{e}"
        );
        let e = Trace::parse("t_ms,delay_ms,loss\n0,1,2\n", "f.csv", true, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`loss`") && e.contains("0..=1"), "{e}");
        let e = Trace::parse("t_ms,delay_ms\n0,abc\n", "f.csv", true, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a number"), "{e}");
    }

    #[test]
    fn times_out_of_range_are_errors_not_panics() {
        let e = Trace::parse("t_ms,delay_ms\n0,1\n1e30,2\n", "f.csv", true, None).unwrap_err();
        assert!(e.to_string().contains("too large"), "{e}");
        for period in [-5.0, f64::NAN, 1e30] {
            let e = Trace::parse("t_ms,delay_ms\n0,1\n10,2\n", "f.csv", true, Some(period))
                .unwrap_err();
            assert!(e.to_string().contains("period_ms"), "{period}: {e}");
        }
    }
}
