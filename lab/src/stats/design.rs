//! The study's vocabulary: a value per metric, the participants' means per
//! task, and who was dropped from an analysis and why.

use std::collections::HashMap;
use std::fmt;

use serde::Serialize;

use super::inference::mean;
use super::{Cell, Metric, RunRow};

/// One value per metric.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PerMetric<T> {
    /// Task completion time.
    pub tct: T,
    /// Deviation to the centre line.
    pub d2c: T,
    /// Steering effort.
    pub se: T,
}

impl<T> PerMetric<T> {
    /// The three from `f` of each metric.
    pub fn from_fn(mut f: impl FnMut(Metric) -> T) -> Self {
        Self {
            tct: f(Metric::Tct),
            d2c: f(Metric::D2c),
            se: f(Metric::Se),
        }
    }

    /// The three from `f` of each metric, or its first error.
    pub fn try_from_fn<E>(mut f: impl FnMut(Metric) -> Result<T, E>) -> Result<Self, E> {
        Ok(Self {
            tct: f(Metric::Tct)?,
            d2c: f(Metric::D2c)?,
            se: f(Metric::Se)?,
        })
    }

    /// The value of `metric`.
    pub fn get(&self, metric: Metric) -> &T {
        match metric {
            Metric::Tct => &self.tct,
            Metric::D2c => &self.d2c,
            Metric::Se => &self.se,
        }
    }
}

/// A task in which a participant has no valid run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MissingCell {
    /// The task.
    pub cell: Cell,
    /// The participant's runs of it (all invalid; 0: never driven).
    pub runs: usize,
}

/// A participant left out of an analysis, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Dropped {
    /// Who.
    pub participant: String,
    /// The tasks without a valid run.
    pub missing: Vec<MissingCell>,
}

impl fmt::Display for Dropped {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: no valid run in ", self.participant)?;
        for (i, missing) in self.missing.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            match missing.runs {
                0 => write!(f, "{} (not driven)", missing.cell)?,
                runs => write!(f, "{} ({runs} runs, all invalid)", missing.cell)?,
            }
        }
        Ok(())
    }
}

/// Each participant's mean of one metric over their valid runs of each task.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParticipantMeans {
    /// The tasks, the columns of `means`.
    pub cells: Vec<Cell>,
    /// The participants kept (a valid run in every task), the rows of
    /// `means`, in the order they first appear in the runs.
    pub participants: Vec<String>,
    /// `means[participant][cell]`.
    pub means: Vec<Vec<f64>>,
    /// The participants left out, and why.
    pub dropped: Vec<Dropped>,
}

impl ParticipantMeans {
    /// The means of task `cell` (a column), one per participant kept.
    pub fn column(&self, cell: usize) -> Vec<f64> {
        self.means.iter().map(|row| row[cell]).collect()
    }
}

/// Each participant's mean of `metric` over their valid runs of each of
/// `cells`. The participants are those with a run of any of `cells`; one
/// without a valid run in some cell is dropped (and listed, with the
/// cells, in [`ParticipantMeans::dropped`]).
pub fn participant_means(rows: &[RunRow], metric: Metric, cells: &[Cell]) -> ParticipantMeans {
    let mut participants: Vec<&str> = Vec::new();
    // (participant, cell) → (runs, sum of the valid ones, valid runs).
    let mut tally: HashMap<(&str, usize), (usize, f64, usize)> = HashMap::new();
    for row in rows {
        let Some(cell) = cells.iter().position(|c| c.contains(row)) else {
            continue;
        };
        if !participants.contains(&row.participant.as_str()) {
            participants.push(&row.participant);
        }
        let entry = tally.entry((&row.participant, cell)).or_insert((0, 0.0, 0));
        entry.0 += 1;
        if row.valid {
            entry.1 += metric.of(row);
            entry.2 += 1;
        }
    }
    let mut result = ParticipantMeans {
        cells: cells.to_vec(),
        participants: Vec::new(),
        means: Vec::new(),
        dropped: Vec::new(),
    };
    for participant in participants {
        let mut means = Vec::with_capacity(cells.len());
        let mut missing = Vec::new();
        for (i, cell) in cells.iter().enumerate() {
            match tally.get(&(participant, i)) {
                Some(&(_, sum, valid)) if valid > 0 => means.push(sum / valid as f64),
                other => missing.push(MissingCell {
                    cell: cell.clone(),
                    runs: other.map_or(0, |t| t.0),
                }),
            }
        }
        if missing.is_empty() {
            result.participants.push(participant.to_owned());
            result.means.push(means);
        } else {
            result.dropped.push(Dropped {
                participant: participant.to_owned(),
                missing,
            });
        }
    }
    result
}

/// Mean and standard deviation (0 for a single run) of `metric` over the
/// valid runs among `rows`, and how many there are; NaN where none is
/// valid.
pub fn valid_spread(rows: &[&RunRow], metric: Metric) -> (f64, f64, usize) {
    let values: Vec<f64> = rows
        .iter()
        .filter(|r| r.valid)
        .map(|r| metric.of(r))
        .collect();
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN, 0);
    }
    let mean = mean(values.iter().copied());
    let var = if n > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    (mean, var.sqrt(), n)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]

    use super::*;
    use crate::stats::TaskDelay;
    use crate::stats::testing::row;

    #[test]
    fn a_participant_without_a_valid_run_in_a_cell_is_dropped() {
        let cells = [
            Cell::dc(TaskDelay::Constant(0)),
            Cell::ptgc("ctra", TaskDelay::Constant(400)),
        ];
        let mut rows = Vec::new();
        for (p, participant) in ["P1", "P2", "P3"].into_iter().enumerate() {
            for (c, cell) in cells.iter().enumerate() {
                for rep in 0..3 {
                    let value = 10.0 * (p + 1) as f64 + c as f64 + f64::from(rep);
                    // P2's last repetition of each task did not finish; P3
                    // was too slow in every PTGC run.
                    let valid = !(participant == "P2" && rep == 2 || participant == "P3" && c == 1);
                    let value = if participant == "P2" && rep == 2 {
                        f64::NAN
                    } else {
                        value
                    };
                    rows.push(row(participant, cell, rep, value, valid));
                }
            }
        }
        // Another task does not count.
        rows.push(row(
            "P3",
            &Cell::dc(TaskDelay::Named("radio".into())),
            0,
            1.0,
            true,
        ));
        let means = participant_means(&rows, Metric::D2c, &cells);
        assert_eq!(means.participants, ["P1", "P2"]);
        // D2C is twice the value: P1 (10, 11, 12) and (11, 12, 13); P2 its
        // two valid runs only, (20, 21) and (21, 22).
        assert_eq!(means.means, [vec![22.0, 24.0], vec![41.0, 43.0]]);
        assert_eq!(means.column(1), [24.0, 43.0]);
        assert_eq!(
            means.dropped,
            [Dropped {
                participant: "P3".to_owned(),
                missing: vec![MissingCell {
                    cell: cells[1].clone(),
                    runs: 3
                }],
            }]
        );
        assert_eq!(
            means.dropped[0].to_string(),
            "P3: no valid run in PTGC (ctra) at 400 ms (3 runs, all invalid)"
        );
        let never = participant_means(&rows[..3], Metric::Tct, &cells);
        assert_eq!(
            never.dropped[0].to_string(),
            "P1: no valid run in PTGC (ctra) at 400 ms (not driven)"
        );
    }
}
