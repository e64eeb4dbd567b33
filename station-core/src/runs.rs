//! `runs.csv`: the results of the paper's user study, one row per run
//! ([`RunRow`], [`read_runs`], [`write_runs`]), and the study's vocabulary
//! that a row is made of: the task ([`Cell`], a framework with its
//! predictor at a [`TaskDelay`]) and the three [`Metric`]s. `ptgc-lab study`
//! writes it for a simulated cohort, `operator-station study` for a person
//! (one file per participant), and `ptgc-lab report` analyses any of them.

use std::collections::HashMap;
use std::fmt;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use protocol::ControlMode;
use serde::{Serialize, Serializer};

/// The columns of `runs.csv`, in order: its header, exactly (a file
/// written before the safety counts has the first [`BEFORE_SAFETY`]).
pub const RUNS_HEADER: [&str; 11] = [
    "participant",
    "control",
    "predictor",
    "delay_ms",
    "repetition",
    "tct_s",
    "d2c_m2",
    "se_deg",
    "valid",
    "collisions",
    "emergency_brakes",
];

/// The columns of a `runs.csv` written before the runs counted their
/// collisions and emergency brakes; read with those counts unknown.
pub const BEFORE_SAFETY: usize = 9;

/// Why `runs.csv` could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum RunsError {
    /// The file's header is not [`RUNS_HEADER`].
    #[error("{}: the header is `{found}`, not `{}`", path.display(), RUNS_HEADER.join(","))]
    Header {
        /// The file.
        path: PathBuf,
        /// The header it has.
        found: String,
    },
    /// A field of a row is not what its column holds.
    #[error("{} line {line}, field `{field}` (`{value}`): {message}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// The line of the row, from 1 (the header is line 1).
        line: u64,
        /// The column.
        field: String,
        /// The text in the field.
        value: String,
        /// What is wrong with it.
        message: String,
    },
    /// A row is malformed as a whole (field count, encoding, a duplicate).
    #[error("{} line {line}: {message}", path.display())]
    Line {
        /// The file.
        path: PathBuf,
        /// The line of the row, from 1.
        line: u64,
        /// What is wrong with it.
        message: String,
    },
    /// The file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// What the CSV library said.
        source: csv::Error,
    },
    /// The file could not be written in place.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
}

/// The loop delay of a task: a constant number of milliseconds, or the
/// name of a delay that is not constant (`radio`, a trace). In `runs.csv`
/// it is the number or the label.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TaskDelay {
    /// A constant loop delay, ms.
    Constant(u64),
    /// A delay process or trace, by name.
    Named(String),
}

/// Why a text is not a [`TaskDelay`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DelayError {
    /// The field is empty.
    #[error("the delay is empty")]
    Empty,
    /// A number that is not a whole, non-negative number of milliseconds.
    #[error("a delay is a whole number of milliseconds or a label, not `{0}`")]
    NotWhole(String),
}

impl FromStr for TaskDelay {
    type Err = DelayError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        if text.is_empty() {
            Err(DelayError::Empty)
        } else if let Ok(ms) = text.parse::<u64>() {
            Ok(Self::Constant(ms))
        } else if text.parse::<f64>().is_ok() {
            // "-200", "200.5", "1e3", "inf": numbers, but not delays.
            Err(DelayError::NotWhole(text.to_owned()))
        } else {
            Ok(Self::Named(text.to_owned()))
        }
    }
}

impl fmt::Display for TaskDelay {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Constant(ms) => write!(f, "{ms} ms"),
            Self::Named(label) => f.write_str(label),
        }
    }
}

impl Serialize for TaskDelay {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Constant(ms) => serializer.serialize_u64(*ms),
            Self::Named(label) => serializer.serialize_str(label),
        }
    }
}

/// `protocol::ControlMode` as `runs.csv` writes it: `dc` or `ptgc`.
#[derive(Serialize)]
#[serde(remote = "ControlMode", rename_all = "lowercase")]
enum ControlModeDef {
    Dc,
    Ptgc,
}

/// One run of the study: one row of `runs.csv`, written by serde as the
/// columns of [`RUNS_HEADER`] and read by [`read_runs`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunRow {
    /// Who drove.
    pub participant: String,
    /// DC or PTGC.
    #[serde(with = "ControlModeDef")]
    pub control: ControlMode,
    /// PTGC's predictor (`ctra`, `mc`, …); none (an empty field) in DC.
    pub predictor: Option<String>,
    /// The loop delay.
    pub delay_ms: TaskDelay,
    /// Which repetition of the task, from 1.
    pub repetition: u32,
    /// Task completion time, s (NaN for a lap not finished).
    pub tct_s: f64,
    /// Deviation to the centre line, m².
    pub d2c_m2: f64,
    /// Steering effort, degrees.
    pub se_deg: f64,
    /// Whether the run passed the validity rules of §V-D.
    pub valid: bool,
    /// Collisions with anything in the run; none (an empty field) where
    /// they were not counted (a station sees no collision; a file from
    /// before the counts).
    pub collisions: Option<u32>,
    /// Times the vehicle's emergency brake was pressed in the run; none
    /// where not counted.
    pub emergency_brakes: Option<u64>,
}

/// Reads `runs.csv`. Every row is checked: its fields parse, a DC run has
/// no predictor and a PTGC run has one, a valid run has finite metrics,
/// and no task's repetition appears twice.
pub fn read_runs(path: &Path) -> Result<Vec<RunRow>, RunsError> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_path(path)
        .map_err(|e| csv_error(path, e))?;
    let headers = reader.headers().map_err(|e| csv_error(path, e))?.clone();
    if headers.iter().ne(RUNS_HEADER)
        && headers
            .iter()
            .ne(RUNS_HEADER[..BEFORE_SAFETY].iter().copied())
    {
        return Err(RunsError::Header {
            path: path.to_owned(),
            found: headers.iter().collect::<Vec<_>>().join(","),
        });
    }
    let mut rows = Vec::new();
    let mut first_line: HashMap<(String, ControlMode, Option<String>, TaskDelay, u32), u64> =
        HashMap::new();
    let mut record = csv::StringRecord::new();
    while reader
        .read_record(&mut record)
        .map_err(|e| csv_error(path, e))?
    {
        let line = record.position().map_or(0, csv::Position::line);
        let row = parse_row(&record)
            .and_then(|row| check_row(&row).map(|()| row))
            .map_err(|(field, message)| RunsError::Field {
                path: path.to_owned(),
                line,
                field: field.to_owned(),
                value: RUNS_HEADER
                    .iter()
                    .position(|name| *name == field)
                    .and_then(|i| record.get(i))
                    .unwrap_or_default()
                    .to_owned(),
                message,
            })?;
        let key = (
            row.participant.clone(),
            row.control,
            row.predictor.clone(),
            row.delay_ms.clone(),
            row.repetition,
        );
        if let Some(first) = first_line.insert(key, line) {
            return Err(RunsError::Line {
                path: path.to_owned(),
                line,
                message: format!(
                    "{} {} repetition {} again (first on line {first})",
                    row.participant,
                    Cell::of(&row),
                    row.repetition
                ),
            });
        }
        rows.push(row);
    }
    Ok(rows)
}

/// Writes `rows` as `runs.csv` (header [`RUNS_HEADER`]) in one step
/// ([`write_whole`]): a crash or a power cut at any point leaves the old
/// file or the new one whole, never half of one.
pub fn write_runs(path: &Path, rows: &[RunRow]) -> Result<(), RunsError> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for row in rows {
        writer.serialize(row).map_err(|e| csv_error(path, e))?;
    }
    let bytes = writer.into_inner().map_err(|e| RunsError::Io {
        path: path.to_owned(),
        source: e.into_error(),
    })?;
    write_whole(path, &bytes).map_err(|source| RunsError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Replaces `path` with `bytes` whole: they go to `FILE.partial` beside it,
/// which is synced to the disk and renamed over `path`, and the directory is
/// synced so the rename lasts too. A study's files are written this way.
pub fn write_whole(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut name = path.file_name().unwrap_or_default().to_owned();
    name.push(".partial");
    let partial = path.with_file_name(name);
    let mut file = std::fs::File::create(&partial)?;
    file.write_all(bytes)?;
    file.sync_all()?;
    std::fs::rename(&partial, path)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Ok(dir) = std::fs::File::open(dir)
    {
        let _ = dir.sync_all();
    }
    Ok(())
}

/// The fields of `record` (of [`RUNS_HEADER`]'s columns, as `write_runs`
/// writes them), or the column at fault and what is wrong.
fn parse_row(record: &csv::StringRecord) -> Result<RunRow, (&'static str, String)> {
    let mut fields: Vec<&str> = record.iter().collect();
    if fields.len() == BEFORE_SAFETY {
        fields.extend(["", ""]);
    }
    let [
        participant,
        control,
        predictor,
        delay_ms,
        repetition,
        tct_s,
        d2c_m2,
        se_deg,
        valid,
        collisions,
        emergency_brakes,
    ] = fields[..]
    else {
        // The CSV reader refuses a row whose length is not the header's.
        return Err(("participant", format!("{} fields", fields.len())));
    };
    let number = |column: &'static str, text: &str| {
        text.parse::<f64>()
            .map_err(|e| (column, format!("not a number: {e}")))
    };
    let count = |column: &'static str, text: &str| {
        (!text.is_empty())
            .then(|| text.parse::<u64>())
            .transpose()
            .map_err(|e| (column, format!("not a count: {e}")))
    };
    Ok(RunRow {
        participant: participant.to_owned(),
        control: match control {
            "dc" => ControlMode::Dc,
            "ptgc" => ControlMode::Ptgc,
            _ => return Err(("control", "not `dc` or `ptgc`".to_owned())),
        },
        predictor: Some(predictor).filter(|p| !p.is_empty()).map(str::to_owned),
        delay_ms: delay_ms
            .parse()
            .map_err(|e: DelayError| ("delay_ms", e.to_string()))?,
        repetition: repetition
            .parse()
            .map_err(|e| ("repetition", format!("not a repetition number: {e}")))?,
        tct_s: number("tct_s", tct_s)?,
        d2c_m2: number("d2c_m2", d2c_m2)?,
        se_deg: number("se_deg", se_deg)?,
        valid: match valid {
            "true" => true,
            "false" => false,
            _ => return Err(("valid", "not `true` or `false`".to_owned())),
        },
        collisions: count("collisions", collisions)?
            .map(|n| u32::try_from(n).map_err(|e| ("collisions", format!("not a count: {e}"))))
            .transpose()?,
        emergency_brakes: count("emergency_brakes", emergency_brakes)?,
    })
}

/// The rules a row must keep beyond its fields' types: the column at
/// fault and what is wrong.
fn check_row(row: &RunRow) -> Result<(), (&'static str, String)> {
    if row.participant.is_empty() {
        return Err(("participant", "the participant is empty".to_owned()));
    }
    if row.repetition == 0 {
        return Err(("repetition", "repetitions count from 1".to_owned()));
    }
    match (row.control, &row.predictor) {
        (ControlMode::Dc, Some(_)) => {
            return Err(("predictor", "a DC run has no predictor".to_owned()));
        }
        (ControlMode::Ptgc, None) => {
            return Err(("predictor", "a PTGC run names its predictor".to_owned()));
        }
        _ => {}
    }
    if row.valid {
        for metric in Metric::ALL {
            if !metric.of(row).is_finite() {
                return Err((
                    metric.column(),
                    "a valid run has finite metrics (an unfinished lap is not valid)".to_owned(),
                ));
            }
        }
    }
    Ok(())
}

/// A CSV library error as ours, naming the line where it has one.
fn csv_error(path: &Path, error: csv::Error) -> RunsError {
    let line = |pos: Option<&csv::Position>| pos.map_or(0, csv::Position::line);
    match error.kind() {
        csv::ErrorKind::UnequalLengths {
            pos,
            expected_len,
            len,
        } => RunsError::Line {
            path: path.to_owned(),
            line: line(pos.as_ref()),
            message: format!("{len} fields, where the header has {expected_len}"),
        },
        csv::ErrorKind::Utf8 { pos, err } => RunsError::Line {
            path: path.to_owned(),
            line: line(pos.as_ref()),
            message: format!("not UTF-8: {err}"),
        },
        // I/O (which the CSV library shows as the system's message) and
        // the writer's errors; rows are parsed by `parse_row`, not serde.
        _ => RunsError::Csv {
            path: path.to_owned(),
            source: error,
        },
    }
}

/// One of the paper's three metrics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Metric {
    /// Task completion time, s.
    Tct,
    /// Deviation to the centre line, m².
    D2c,
    /// Steering effort, degrees.
    Se,
}

impl Metric {
    /// The three, in the order of their columns in `runs.csv`.
    pub const ALL: [Self; 3] = [Self::Tct, Self::D2c, Self::Se];

    /// The metric's value in `row`.
    pub fn of(self, row: &RunRow) -> f64 {
        match self {
            Self::Tct => row.tct_s,
            Self::D2c => row.d2c_m2,
            Self::Se => row.se_deg,
        }
    }

    /// Its column in `runs.csv`.
    pub fn column(self) -> &'static str {
        match self {
            Self::Tct => "tct_s",
            Self::D2c => "d2c_m2",
            Self::Se => "se_deg",
        }
    }
}

/// One task of the study: a framework (with its predictor) at a delay.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize)]
pub struct Cell {
    /// DC or PTGC.
    #[serde(with = "ControlModeDef")]
    pub control: ControlMode,
    /// PTGC's predictor; none in DC.
    pub predictor: Option<String>,
    /// The loop delay.
    pub delay: TaskDelay,
}

impl Cell {
    /// DC at `delay`.
    pub fn dc(delay: TaskDelay) -> Self {
        Self {
            control: ControlMode::Dc,
            predictor: None,
            delay,
        }
    }

    /// PTGC with `predictor` at `delay`.
    pub fn ptgc(predictor: &str, delay: TaskDelay) -> Self {
        Self {
            control: ControlMode::Ptgc,
            predictor: Some(predictor.to_owned()),
            delay,
        }
    }

    /// The task `row` is a run of.
    pub fn of(row: &RunRow) -> Self {
        Self {
            control: row.control,
            predictor: row.predictor.clone(),
            delay: row.delay_ms.clone(),
        }
    }

    /// Whether `row` is a run of this task.
    pub fn contains(&self, row: &RunRow) -> bool {
        row.control == self.control && row.predictor == self.predictor && row.delay_ms == self.delay
    }
}

impl fmt::Display for Cell {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.control, &self.predictor) {
            (ControlMode::Dc, _) => write!(f, "DC at {}", self.delay),
            (ControlMode::Ptgc, Some(predictor)) => {
                write!(f, "PTGC ({predictor}) at {}", self.delay)
            }
            (ControlMode::Ptgc, None) => write!(f, "PTGC at {}", self.delay),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_parse_as_numbers_or_labels() {
        assert_eq!("200".parse(), Ok(TaskDelay::Constant(200)));
        assert_eq!("radio".parse(), Ok(TaskDelay::Named("radio".to_owned())));
        assert_eq!("".parse::<TaskDelay>(), Err(DelayError::Empty));
        for number in ["-200", "200.5", "1e3", "inf"] {
            assert_eq!(
                number.parse::<TaskDelay>(),
                Err(DelayError::NotWhole(number.to_owned()))
            );
        }
    }

    fn row(participant: &str, cell: &Cell, repetition: u32, value: f64, valid: bool) -> RunRow {
        RunRow {
            participant: participant.to_owned(),
            control: cell.control,
            predictor: cell.predictor.clone(),
            delay_ms: cell.delay.clone(),
            repetition,
            tct_s: value,
            d2c_m2: 2.0 * value,
            se_deg: 3.0 * value,
            valid,
            collisions: None,
            emergency_brakes: None,
        }
    }

    fn write(text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.csv");
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    const HEADER: &str =
        "participant,control,predictor,delay_ms,repetition,tct_s,d2c_m2,se_deg,valid\n";

    fn read_error(body: &str) -> String {
        let (_dir, path) = write(&format!("{HEADER}{body}"));
        let error = read_runs(&path).unwrap_err().to_string();
        error.replace(&path.display().to_string(), "runs.csv")
    }

    #[test]
    fn a_bad_line_is_named_with_its_field() {
        let good = "P1,dc,,0,1,100.5,20.25,3.5,true\n";
        for (bad, error) in [
            (
                "P1,dc,,200,1,100.5,20.25,3.5,yes\n",
                "runs.csv line 3, field `valid` (`yes`): not `true` or `false`",
            ),
            (
                "P1,dx,,200,1,100.5,20.25,3.5,true\n",
                "runs.csv line 3, field `control` (`dx`): not `dc` or `ptgc`",
            ),
            (
                "P1,dc,,-200,1,100.5,20.25,3.5,true\n",
                "runs.csv line 3, field `delay_ms` (`-200`): a delay is a whole number of milliseconds or a label, not `-200`",
            ),
            (
                "P1,dc,,200,first,100.5,20.25,3.5,true\n",
                "runs.csv line 3, field `repetition` (`first`): not a repetition number: invalid digit found in string",
            ),
            (
                "P1,dc,,200,1,fast,20.25,3.5,true\n",
                "runs.csv line 3, field `tct_s` (`fast`): not a number: invalid float literal",
            ),
            (
                "P1,dc,ctra,200,1,100.5,20.25,3.5,true\n",
                "runs.csv line 3, field `predictor` (`ctra`): a DC run has no predictor",
            ),
            (
                "P1,ptgc,,200,1,100.5,20.25,3.5,true\n",
                "runs.csv line 3, field `predictor` (``): a PTGC run names its predictor",
            ),
            (
                "P1,dc,,200,1,NaN,20.25,3.5,true\n",
                "runs.csv line 3, field `tct_s` (`NaN`): a valid run has finite metrics (an unfinished lap is not valid)",
            ),
            (
                "P1,dc,,200,0,100.5,20.25,3.5,true\n",
                "runs.csv line 3, field `repetition` (`0`): repetitions count from 1",
            ),
            (
                "P1,dc,,200,1,100.5,20.25\n",
                "runs.csv line 3: 7 fields, where the header has 9",
            ),
            (
                "P1,dc,,0,1,99,20,3,false\n",
                "runs.csv line 3: P1 DC at 0 ms repetition 1 again (first on line 2)",
            ),
        ] {
            assert_eq!(read_error(&format!("{good}{bad}")), error);
        }
        let (_dir, path) = write("participant,control,delay_ms\nP1,dc,0\n");
        assert!(read_runs(&path).unwrap_err().to_string().ends_with(
            "the header is `participant,control,delay_ms`, not \
             `participant,control,predictor,delay_ms,repetition,tct_s,d2c_m2,se_deg,valid,collisions,emergency_brakes`"
        ));
    }

    #[test]
    fn the_safety_counts_are_read_where_the_file_has_them() {
        let header = RUNS_HEADER.join(",");
        let (_dir, path) = write(&format!(
            "{header}\nP1,dc,,0,1,100.5,20.25,3.5,true,2,5\nP1,dc,,0,2,100.5,20.25,3.5,true,,\n"
        ));
        let rows = read_runs(&path).unwrap();
        assert_eq!(
            (rows[0].collisions, rows[0].emergency_brakes),
            (Some(2), Some(5))
        );
        assert_eq!((rows[1].collisions, rows[1].emergency_brakes), (None, None));
        let (_dir, path) = write(&format!("{header}\nP1,dc,,0,1,100.5,20.25,3.5,true,-1,0\n"));
        let e = read_runs(&path).unwrap_err().to_string();
        assert!(
            e.ends_with("field `collisions` (`-1`): not a count: invalid digit found in string"),
            "{e}"
        );
        // A file from before the counts: read, the counts unknown.
        let (_dir, path) = write(&format!("{HEADER}P1,dc,,0,1,100.5,20.25,3.5,true\n"));
        assert_eq!(read_runs(&path).unwrap()[0].collisions, None);
    }

    #[test]
    fn runs_round_trip_through_the_file() {
        let rows = vec![
            row("P1", &Cell::dc(TaskDelay::Constant(0)), 1, 101.25, true),
            row(
                "P1",
                &Cell::ptgc("mc", TaskDelay::Named("radio".into())),
                3,
                f64::NAN,
                false,
            ),
            row(
                "P2",
                &Cell::ptgc("ctra", TaskDelay::Constant(1000)),
                2,
                0.1 + 0.2,
                true,
            ),
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.csv");
        write_runs(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            text.lines().take(3).collect::<Vec<_>>(),
            [
                RUNS_HEADER.join(",").as_str(),
                "P1,dc,,0,1,101.25,202.5,303.75,true,,",
                "P1,ptgc,mc,radio,3,NaN,NaN,NaN,false,,",
            ]
        );
        assert!(
            !dir.path().join("runs.csv.partial").exists(),
            "written whole and renamed"
        );
        let back = read_runs(&path).unwrap();
        assert_eq!(back[0], rows[0]);
        assert!(back[1].tct_s.is_nan() && back[1].delay_ms == rows[1].delay_ms);
        assert_eq!(back[2], rows[2]);
    }
}
