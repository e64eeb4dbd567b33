//! The statistics of the paper's user study (§V-E/F, Tables III–VII).
//!
//! The study is within-subject: every participant drives every task, three
//! times. The tasks are Control (DC, PTGC) × Delay (the constant loop
//! delays, 200–1000 ms in the paper) plus a 0 ms baseline in DC only.
//! Its results are one CSV file, `runs.csv` ([`RunRow`], [`read_runs`],
//! [`write_runs`], from `station_core::runs`), one row per run.
//!
//! The analysis ([`Analysis`]) follows the paper:
//!
//! 1. **Aggregation** ([`participant_means`]): each participant's mean over
//!    their *valid* repetitions of each task. A participant without a valid
//!    run in some task is dropped from the analysis, as the paper dropped
//!    one whose average speed was too low (297 → 264 records); the result
//!    says who and why ([`Dropped`]). [`Analysis`] drops over all the tasks
//!    of the design at once, so every table below is over the same
//!    participants.
//! 2. **Tables III–V** ([`rm_anova_two_way`]): a two-way repeated-measures
//!    ANOVA of Control × Delay, both within-subject, on balanced complete
//!    data, with no sphericity correction (the same as statsmodels'
//!    `AnovaRM`; with complete balanced data type III sums of squares are
//!    the ordinary ones). Each effect is tested against its own
//!    effect × subject error term.
//! 3. **Table VI** ([`rm_anova_one_way`], [`paired_t_test`],
//!    [`bonferroni`]): in DC, each delay level against the 0 ms baseline. For
//!    a within-subject factor each pairwise comparison is a paired t-test
//!    (as SPSS's pairwise comparisons of a repeated-measures factor are);
//!    the P values are Bonferroni-adjusted over all pairs of the six levels
//!    (15, as in SPSS's table), or over the number of comparisons given.
//!    The mean difference is signed as the paper signs it, 0 ms − level.
//! 4. **Fig. 10**: Fisher's least significant difference for DC vs PTGC at
//!    each delay: an unadjusted paired t-test per level. Fisher's LSD is
//!    *protected*: it is only read where the omnibus test was significant
//!    (here: the Control main effect or the Control × Delay interaction,
//!    P < [`ALPHA`]); [`MetricAnalysis::lsd_protected`] says whether it
//!    was, and a pair counts as significant only where it was.
//! 5. **Table VII** ([`normalised_improvement`]): eq. 20–21.

use std::collections::{BTreeSet, HashMap};
use std::fmt;
use std::num::NonZeroUsize;

use protocol::ControlMode;
use serde::Serialize;
pub use station_core::runs::{
    Cell, Delay, DelayError, Metric, RUNS_HEADER, RunRow, RunsError, read_runs, write_runs,
};
use statrs::distribution::{ContinuousCDF, FisherSnedecor, StudentsT};

/// The significance level of the paper's tests.
pub const ALPHA: f64 = 0.05;

/// Why the statistics could not be had.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    /// `runs.csv` could not be read or written.
    #[error(transparent)]
    Runs(#[from] RunsError),
    /// The data do not have the shape a test needs (too few subjects or
    /// levels, unequal rows, a value that is not finite).
    #[error("{0}")]
    Shape(String),
    /// The runs do not make the study's design.
    #[error("the runs do not make the study's design: {0}")]
    Design(String),
    /// Too few participants have a valid run in every task.
    #[error(
        "{used} participant(s) with a valid run in every task, at least 2 needed; dropped: {}",
        if dropped.is_empty() {
            "none".to_owned()
        } else {
            dropped.iter().map(ToString::to_string).collect::<Vec<_>>().join("; ")
        }
    )]
    TooFewParticipants {
        /// Participants left.
        used: usize,
        /// The others, and why.
        dropped: Vec<Dropped>,
    },
}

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

/// One effect of an ANOVA: its F-test against its error term.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Effect {
    /// Sum of squares of the effect.
    pub ss: f64,
    /// Its degrees of freedom.
    pub df: usize,
    /// Sum of squares of its error term.
    pub ss_error: f64,
    /// The error term's degrees of freedom.
    pub df_error: usize,
    /// (ss / df) / (ss_error / df_error): infinite where the error term is
    /// 0 and the effect is not, NaN where both are 0.
    pub f: f64,
    /// P(F(df, df_error) ≥ f): 0 where `f` is infinite, NaN where it is.
    pub p: f64,
}

impl Effect {
    fn test(ss: f64, df: usize, ss_error: f64, df_error: usize) -> Result<Self, StatsError> {
        let f = (ss / df as f64) / (ss_error / df_error as f64);
        let p = if f.is_nan() {
            f64::NAN
        } else {
            FisherSnedecor::new(df as f64, df_error as f64)
                .map_err(|e| StatsError::Shape(format!("F({df}, {df_error}): {e}")))?
                .sf(f)
        };
        Ok(Self {
            ss,
            df,
            ss_error,
            df_error,
            f,
            p,
        })
    }

    /// Whether P < `alpha`.
    pub fn is_significant(&self, alpha: f64) -> bool {
        self.p < alpha
    }
}

/// A two-way repeated-measures ANOVA: factors A and B, both within-subject.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TwoWayAnova {
    /// Factor A, against A × subject.
    pub a: Effect,
    /// Factor B, against B × subject.
    pub b: Effect,
    /// A × B, against A × B × subject.
    pub ab: Effect,
}

/// Checks that `rows` are at least 2 rows of `len` ≥ 2 finite values
/// each; `len`.
fn check_rows(rows: &[Vec<f64>], what: &str) -> Result<usize, StatsError> {
    if rows.len() < 2 {
        return Err(StatsError::Shape(format!(
            "{what}: {} subject(s), at least 2 needed",
            rows.len()
        )));
    }
    let len = rows[0].len();
    if len < 2 {
        return Err(StatsError::Shape(format!(
            "{what}: {len} level(s), at least 2 needed"
        )));
    }
    if let Some(s) = rows.iter().position(|row| row.len() != len) {
        return Err(StatsError::Shape(format!(
            "{what}: subject {s} has {} values, subject 0 has {len}",
            rows[s].len()
        )));
    }
    if rows.iter().flatten().any(|y| !y.is_finite()) {
        return Err(StatsError::Shape(format!("{what}: a value is not finite")));
    }
    Ok(len)
}

/// Checks that `cells` are at least 2 subjects of a × b finite values,
/// a, b ≥ 2; (a, b).
fn check_two_way(cells: &[Vec<Vec<f64>>]) -> Result<(usize, usize), StatsError> {
    let what = "two-way ANOVA";
    let a = cells.first().map_or(0, Vec::len);
    let b = cells.first().and_then(|s| s.first()).map_or(0, Vec::len);
    if cells.len() < 2 || a < 2 || b < 2 {
        return Err(StatsError::Shape(format!(
            "{what}: {} subject(s) of {a} × {b} values, at least 2 of 2 × 2 needed",
            cells.len()
        )));
    }
    if let Some(s) = cells
        .iter()
        .position(|subject| subject.len() != a || subject.iter().any(|row| row.len() != b))
    {
        return Err(StatsError::Shape(format!(
            "{what}: subject {s} does not have {a} × {b} values as subject 0 has"
        )));
    }
    if cells.iter().flatten().flatten().any(|y| !y.is_finite()) {
        return Err(StatsError::Shape(format!("{what}: a value is not finite")));
    }
    Ok((a, b))
}

fn mean(values: impl IntoIterator<Item = f64>) -> f64 {
    let (sum, n) = values
        .into_iter()
        .fold((0.0, 0usize), |(sum, n), y| (sum + y, n + 1));
    sum / n as f64
}

fn sum_of_squares(values: impl IntoIterator<Item = f64>) -> f64 {
    values.into_iter().map(|v| v * v).sum()
}

/// Two-way repeated-measures ANOVA of `cells[subject][a][b]`: balanced,
/// complete, both factors within-subject, no sphericity correction (as
/// statsmodels' `AnovaRM`). A is tested against A × S, B against B × S,
/// A × B against A × B × S.
pub fn rm_anova_two_way(cells: &[Vec<Vec<f64>>]) -> Result<TwoWayAnova, StatsError> {
    let (a, b) = check_two_way(cells)?;
    let flat: Vec<Vec<f64>> = cells.iter().flatten().cloned().collect();
    let n = cells.len();
    let y = |s: usize, i: usize, j: usize| cells[s][i][j];
    let grand = mean(flat.iter().flatten().copied());
    let subject: Vec<f64> = (0..n)
        .map(|s| mean(cells[s].iter().flatten().copied()))
        .collect();
    let level_a: Vec<f64> = (0..a)
        .map(|i| mean((0..n).flat_map(|s| (0..b).map(move |j| y(s, i, j)))))
        .collect();
    let level_b: Vec<f64> = (0..b)
        .map(|j| mean((0..n).flat_map(|s| (0..a).map(move |i| y(s, i, j)))))
        .collect();
    let cell_ab: Vec<Vec<f64>> = (0..a)
        .map(|i| (0..b).map(|j| mean((0..n).map(|s| y(s, i, j)))).collect())
        .collect();
    let subject_a: Vec<Vec<f64>> = (0..n)
        .map(|s| (0..a).map(|i| mean((0..b).map(|j| y(s, i, j)))).collect())
        .collect();
    let subject_b: Vec<Vec<f64>> = (0..n)
        .map(|s| (0..b).map(|j| mean((0..a).map(|i| y(s, i, j)))).collect())
        .collect();

    let (subject, level_a, level_b) = (&subject, &level_a, &level_b);
    let (cell_ab, subject_a, subject_b) = (&cell_ab, &subject_a, &subject_b);
    let ab_pairs = || (0..a).flat_map(move |i| (0..b).map(move |j| (i, j)));
    let ss_a = (n * b) as f64 * sum_of_squares(level_a.iter().map(|m| m - grand));
    let ss_b = (n * a) as f64 * sum_of_squares(level_b.iter().map(|m| m - grand));
    let ss_ab = n as f64
        * sum_of_squares(ab_pairs().map(|(i, j)| cell_ab[i][j] - level_a[i] - level_b[j] + grand));
    let ss_as =
        b as f64
            * sum_of_squares((0..n).flat_map(|s| {
                (0..a).map(move |i| subject_a[s][i] - subject[s] - level_a[i] + grand)
            }));
    let ss_bs =
        a as f64
            * sum_of_squares((0..n).flat_map(|s| {
                (0..b).map(move |j| subject_b[s][j] - subject[s] - level_b[j] + grand)
            }));
    let ss_abs = sum_of_squares((0..n).flat_map(|s| {
        ab_pairs().map(move |(i, j)| {
            y(s, i, j) - subject_a[s][i] - subject_b[s][j] - cell_ab[i][j]
                + subject[s]
                + level_a[i]
                + level_b[j]
                - grand
        })
    }));
    let (df_a, df_b, df_s) = (a - 1, b - 1, n - 1);
    Ok(TwoWayAnova {
        a: Effect::test(ss_a, df_a, ss_as, df_a * df_s)?,
        b: Effect::test(ss_b, df_b, ss_bs, df_b * df_s)?,
        ab: Effect::test(ss_ab, df_a * df_b, ss_abs, df_a * df_b * df_s)?,
    })
}

/// One-way repeated-measures ANOVA of `cells[subject][level]`: the levels
/// against level × subject, no sphericity correction.
pub fn rm_anova_one_way(cells: &[Vec<f64>]) -> Result<Effect, StatsError> {
    let k = check_rows(cells, "one-way ANOVA")?;
    let n = cells.len();
    let grand = mean(cells.iter().flatten().copied());
    let subject: Vec<f64> = cells.iter().map(|row| mean(row.iter().copied())).collect();
    let level: Vec<f64> = (0..k)
        .map(|j| mean(cells.iter().map(|row| row[j])))
        .collect();
    let ss = n as f64 * sum_of_squares(level.iter().map(|m| m - grand));
    let ss_error = sum_of_squares(cells.iter().zip(&subject).flat_map(|(row, subject)| {
        row.iter()
            .zip(&level)
            .map(move |(y, level)| y - subject - level + grand)
    }));
    Effect::test(ss, k - 1, ss_error, (k - 1) * (n - 1))
}

/// A paired t-test of x against y.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PairedT {
    /// Pairs.
    pub n: usize,
    /// Mean of x − y.
    pub mean_difference: f64,
    /// mean_difference / (sd of x − y / √n): ±infinite where every
    /// difference is the same non-zero value, NaN where all are 0.
    pub t: f64,
    /// n − 1.
    pub df: usize,
    /// Two-sided P: 0 where `t` is infinite, NaN where it is.
    pub p: f64,
}

/// The paired t-test of `x` against `y` (as `scipy.stats.ttest_rel`).
pub fn paired_t_test(x: &[f64], y: &[f64]) -> Result<PairedT, StatsError> {
    if x.len() != y.len() {
        return Err(StatsError::Shape(format!(
            "paired t-test: {} values against {}",
            x.len(),
            y.len()
        )));
    }
    let n = x.len();
    if n < 2 {
        return Err(StatsError::Shape(format!(
            "paired t-test: {n} pair, at least 2 needed"
        )));
    }
    if x.iter().chain(y).any(|v| !v.is_finite()) {
        return Err(StatsError::Shape(
            "paired t-test: a value is not finite".to_owned(),
        ));
    }
    let differences: Vec<f64> = x.iter().zip(y).map(|(x, y)| x - y).collect();
    let mean_difference = mean(differences.iter().copied());
    let df = n - 1;
    let se = standard_error(&differences);
    let t = mean_difference / se;
    let p = if t.is_nan() {
        f64::NAN
    } else {
        let distribution = StudentsT::new(0.0, 1.0, df as f64)
            .map_err(|e| StatsError::Shape(format!("t({df}): {e}")))?;
        2.0 * distribution.sf(t.abs())
    };
    Ok(PairedT {
        n,
        mean_difference,
        t,
        df,
        p,
    })
}

/// The standard error of the mean of `values`: the sample standard
/// deviation (n − 1) over √n.
fn standard_error(values: &[f64]) -> f64 {
    let n = values.len() as f64;
    let m = mean(values.iter().copied());
    let variance = values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0);
    (variance / n).sqrt()
}

/// The Bonferroni-adjusted `p` of one of `comparisons` tests: p ×
/// comparisons, at most 1 (NaN stays NaN).
pub fn bonferroni(p: f64, comparisons: NonZeroUsize) -> f64 {
    if p.is_nan() {
        p
    } else {
        (p * comparisons.get() as f64).min(1.0)
    }
}

/// The number of pairs among `levels` levels: levels × (levels − 1) / 2.
pub fn all_pairs(levels: usize) -> usize {
    levels * levels.saturating_sub(1) / 2
}

/// Eq. 20, signed: the improvement of PTGC (`r_ptgc`) over DC (`r_dc`)
/// relative to how much DC lost against the 0 ms baseline (`r_0`),
/// (r_dc − r_ptgc) / |r_dc − r_0|: positive where PTGC is better (every
/// metric is better lower). The paper writes |r_dc − r_ptgc|; the sign
/// keeps a PTGC that is worse from counting as an improvement. 0 where
/// the difference is not `significant`; none where it is and r_dc = r_0.
pub fn normalised_improvement(r_dc: f64, r_ptgc: f64, r_0: f64, significant: bool) -> Option<f64> {
    if !significant {
        Some(0.0)
    } else if r_dc == r_0 {
        None
    } else {
        Some((r_dc - r_ptgc) / (r_dc - r_0).abs())
    }
}

/// Table VI's row: DC at one delay against DC at 0 ms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BaselineComparison {
    /// The delay, ms.
    pub delay_ms: u64,
    /// Mean of 0 ms − this delay (as the paper signs it).
    pub mean_difference: f64,
    /// The paired t statistic of 0 ms against this delay.
    pub t: f64,
    /// Its degrees of freedom.
    pub df: usize,
    /// Its unadjusted two-sided P.
    pub p: f64,
    /// P, Bonferroni-adjusted over [`Analysis::comparisons`].
    pub p_bonferroni: f64,
}

/// Fisher's LSD of DC against PTGC at one delay (Fig. 10).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LsdPair {
    /// The delay, ms.
    pub delay_ms: u64,
    /// Mean of the participants' means in DC.
    pub mean_dc: f64,
    /// Its standard error (sample sd / √n).
    pub se_dc: f64,
    /// Mean of the participants' means in PTGC.
    pub mean_ptgc: f64,
    /// Its standard error.
    pub se_ptgc: f64,
    /// The paired t statistic of DC against PTGC.
    pub t: f64,
    /// Its degrees of freedom.
    pub df: usize,
    /// Its two-sided P, unadjusted (Fisher's LSD).
    pub p: f64,
    /// P < [`ALPHA`] and the omnibus test was significant
    /// ([`MetricAnalysis::lsd_protected`]).
    pub significant: bool,
}

/// Everything about one metric.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricAnalysis {
    /// Tables III–V: the Control main effect.
    pub control: Effect,
    /// Tables III–V: the Delay main effect.
    pub delay: Effect,
    /// Tables III–V: Control × Delay.
    pub interaction: Effect,
    /// The one-way RM ANOVA of DC over 0 ms and the delays.
    pub dc_one_way: Effect,
    /// Table VI: each delay in DC against the 0 ms baseline.
    pub baseline: Vec<BaselineComparison>,
    /// The mean of the participants' means in DC at 0 ms (r_0 of eq. 20).
    pub baseline_mean: f64,
    /// Whether Fisher's LSD may be read: the Control main effect or the
    /// Control × Delay interaction is significant at [`ALPHA`].
    pub lsd_protected: bool,
    /// Fig. 10: DC against PTGC at each delay.
    pub lsd: Vec<LsdPair>,
}

/// Table VII's column: the normalised improvements at one delay.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Improvement {
    /// The delay, ms.
    pub delay_ms: u64,
    /// P_TCT, P_D2C, P_SE (eq. 20; see [`normalised_improvement`]).
    pub metrics: PerMetric<Option<f64>>,
    /// P_ove (eq. 21): their mean; none where one is.
    pub overall: Option<f64>,
}

/// How many runs the analysis saw and used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// Runs of the design's tasks (the paper's 297).
    pub records: usize,
    /// Of which valid.
    pub valid: usize,
    /// Valid runs of the participants kept: the runs the means are of.
    pub used: usize,
    /// Runs of other tasks (other predictors, delays that are not
    /// constant, DC at delays PTGC was not driven at), not analysed.
    pub outside_design: usize,
}

/// The paper's analysis of one predictor's study (§V-F, Tables III–VII).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Analysis {
    /// PTGC's predictor analysed.
    pub predictor: String,
    /// The Delay factor's levels: the constant delays above 0 at which
    /// PTGC with the predictor was driven, ms.
    pub delays_ms: Vec<u64>,
    /// Bonferroni's number of comparisons in Table VI.
    pub comparisons: usize,
    /// The runs.
    pub counts: Counts,
    /// The participants kept: a valid run in every task of the design.
    pub participants: Vec<String>,
    /// The others, and why.
    pub dropped: Vec<Dropped>,
    /// Tables III–VI and the LSD pairs, per metric.
    pub metrics: PerMetric<MetricAnalysis>,
    /// Table VII, per delay.
    pub improvement: Vec<Improvement>,
}

impl Analysis {
    /// The analysis of `predictor`'s runs in `rows`, with Table VI's
    /// Bonferroni adjustment over all pairs of its levels (0 ms and the
    /// delays: 15 for the paper's six).
    pub fn new(rows: &[RunRow], predictor: &str) -> Result<Self, StatsError> {
        let levels = design_delays(rows, predictor)?.len() + 1;
        let comparisons = NonZeroUsize::new(all_pairs(levels))
            .ok_or_else(|| StatsError::Design("fewer than two DC levels".to_owned()))?;
        Self::with_comparisons(rows, predictor, comparisons)
    }

    /// The analysis of `predictor`'s runs in `rows`, with Table VI's
    /// Bonferroni adjustment over `comparisons` comparisons.
    ///
    /// The design: DC at 0 ms, and DC and PTGC with `predictor` at each
    /// constant delay above 0 at which PTGC with `predictor` was driven.
    pub fn with_comparisons(
        rows: &[RunRow],
        predictor: &str,
        comparisons: NonZeroUsize,
    ) -> Result<Self, StatsError> {
        let delays_ms = design_delays(rows, predictor)?;
        // Columns: DC at 0 ms, DC at each delay, PTGC at each delay.
        let cells: Vec<Cell> = std::iter::once(Cell::dc(Delay::Constant(0)))
            .chain(delays_ms.iter().map(|&d| Cell::dc(Delay::Constant(d))))
            .chain(
                delays_ms
                    .iter()
                    .map(|&d| Cell::ptgc(predictor, Delay::Constant(d))),
            )
            .collect();
        let means = PerMetric::from_fn(|metric| participant_means(rows, metric, &cells));
        // Validity is a run's, not a metric's: every metric keeps the same
        // participants.
        let kept = &means.tct;
        if kept.participants.len() < 2 {
            return Err(StatsError::TooFewParticipants {
                used: kept.participants.len(),
                dropped: kept.dropped.clone(),
            });
        }
        let in_design = |row: &&RunRow| cells.iter().any(|c| c.contains(row));
        let counts = Counts {
            records: rows.iter().filter(in_design).count(),
            valid: rows.iter().filter(in_design).filter(|r| r.valid).count(),
            used: rows
                .iter()
                .filter(in_design)
                .filter(|r| r.valid && kept.participants.contains(&r.participant))
                .count(),
            outside_design: rows.iter().filter(|r| !in_design(r)).count(),
        };
        let metrics = PerMetric::try_from_fn(|metric| {
            analyse_metric(means.get(metric), &delays_ms, comparisons)
        })?;
        let improvement = delays_ms
            .iter()
            .enumerate()
            .map(|(j, &delay_ms)| {
                let metrics = PerMetric::try_from_fn(|metric| {
                    let m = metrics.get(metric);
                    let pair = &m.lsd[j];
                    Ok::<_, StatsError>(normalised_improvement(
                        pair.mean_dc,
                        pair.mean_ptgc,
                        m.baseline_mean,
                        pair.significant,
                    ))
                })?;
                let overall = match (metrics.tct, metrics.d2c, metrics.se) {
                    (Some(tct), Some(d2c), Some(se)) => Some((tct + d2c + se) / 3.0),
                    _ => None,
                };
                Ok(Improvement {
                    delay_ms,
                    metrics,
                    overall,
                })
            })
            .collect::<Result<Vec<_>, StatsError>>()?;
        Ok(Self {
            predictor: predictor.to_owned(),
            delays_ms,
            comparisons: comparisons.get(),
            counts,
            participants: kept.participants.clone(),
            dropped: kept.dropped.clone(),
            metrics,
            improvement,
        })
    }
}

/// The Delay factor's levels: the constant delays above 0 of PTGC with
/// `predictor`, ascending; at least two, and a DC baseline at 0 ms.
fn design_delays(rows: &[RunRow], predictor: &str) -> Result<Vec<u64>, StatsError> {
    let delays: BTreeSet<u64> = rows
        .iter()
        .filter(|r| r.control == ControlMode::Ptgc && r.predictor.as_deref() == Some(predictor))
        .filter_map(|r| match r.delay_ms {
            Delay::Constant(ms) if ms > 0 => Some(ms),
            _ => None,
        })
        .collect();
    if delays.len() < 2 {
        return Err(StatsError::Design(format!(
            "PTGC with `{predictor}` at {} constant delay(s) above 0 ms, at least 2 needed",
            delays.len()
        )));
    }
    let baseline = Cell::dc(Delay::Constant(0));
    if !rows.iter().any(|r| baseline.contains(r)) {
        return Err(StatsError::Design(
            "no DC run at 0 ms (the baseline)".to_owned(),
        ));
    }
    Ok(delays.into_iter().collect())
}

/// Tables III–VI and the LSD pairs of one metric, from the means of the
/// columns DC at 0 ms, DC at each of `delays_ms`, PTGC at each.
fn analyse_metric(
    means: &ParticipantMeans,
    delays_ms: &[u64],
    comparisons: NonZeroUsize,
) -> Result<MetricAnalysis, StatsError> {
    let k = delays_ms.len();
    let dc = |j: usize| 1 + j;
    let ptgc = |j: usize| 1 + k + j;
    let two_way: Vec<Vec<Vec<f64>>> = means
        .means
        .iter()
        .map(|row| {
            vec![
                (0..k).map(|j| row[dc(j)]).collect(),
                (0..k).map(|j| row[ptgc(j)]).collect(),
            ]
        })
        .collect();
    let anova = rm_anova_two_way(&two_way)?;
    let one_way: Vec<Vec<f64>> = means.means.iter().map(|row| row[..=k].to_vec()).collect();
    let dc_one_way = rm_anova_one_way(&one_way)?;
    let baseline_column = means.column(0);
    let baseline = delays_ms
        .iter()
        .enumerate()
        .map(|(j, &delay_ms)| {
            let test = paired_t_test(&baseline_column, &means.column(dc(j)))?;
            Ok(BaselineComparison {
                delay_ms,
                mean_difference: test.mean_difference,
                t: test.t,
                df: test.df,
                p: test.p,
                p_bonferroni: bonferroni(test.p, comparisons),
            })
        })
        .collect::<Result<Vec<_>, StatsError>>()?;
    let lsd_protected = anova.a.is_significant(ALPHA) || anova.ab.is_significant(ALPHA);
    let lsd = delays_ms
        .iter()
        .enumerate()
        .map(|(j, &delay_ms)| {
            let (x, y) = (means.column(dc(j)), means.column(ptgc(j)));
            let test = paired_t_test(&x, &y)?;
            Ok(LsdPair {
                delay_ms,
                mean_dc: mean(x.iter().copied()),
                se_dc: standard_error(&x),
                mean_ptgc: mean(y.iter().copied()),
                se_ptgc: standard_error(&y),
                t: test.t,
                df: test.df,
                p: test.p,
                significant: lsd_protected && test.p < ALPHA,
            })
        })
        .collect::<Result<Vec<_>, StatsError>>()?;
    Ok(MetricAnalysis {
        control: anova.a,
        delay: anova.b,
        interaction: anova.ab,
        dc_one_way,
        baseline,
        baseline_mean: mean(baseline_column),
        lsd_protected,
        lsd,
    })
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

/// The paper's Fig. 11 at one delay: each participant's overall
/// improvement (eq. 20–21 with the group's DC and baseline means as the
/// denominators, not set to 0), their mean and standard error, and a
/// t-test of the mean against 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OverallImprovement {
    /// The delay, ms.
    pub delay_ms: u64,
    /// Mean over the participants.
    pub mean: f64,
    /// Its standard error.
    pub se: f64,
    /// The test against no improvement.
    pub test: PairedT,
}

/// [`OverallImprovement`] at each of `analysis`'s delays, over its
/// participants.
pub fn overall_by_participant(
    rows: &[RunRow],
    analysis: &Analysis,
) -> Result<Vec<OverallImprovement>, StatsError> {
    let n = analysis.participants.len();
    let mut out = Vec::new();
    for &delay_ms in &analysis.delays_ms {
        let cells = [
            Cell::dc(Delay::Constant(0)),
            Cell::dc(Delay::Constant(delay_ms)),
            Cell::ptgc(&analysis.predictor, Delay::Constant(delay_ms)),
        ];
        let mut overall = vec![0.0; n];
        for metric in Metric::ALL {
            let means = participant_means(rows, metric, &cells);
            let kept: Vec<&Vec<f64>> = analysis
                .participants
                .iter()
                .map(|p| {
                    let i = means.participants.iter().position(|q| q == p)?;
                    means.means.get(i)
                })
                .collect::<Option<_>>()
                .ok_or_else(|| {
                    StatsError::Design(format!(
                        "a participant of the analysis lacks a valid run at {delay_ms} ms"
                    ))
                })?;
            let column = |c: usize| mean(kept.iter().map(|r| r[c]));
            let span = (column(1) - column(0)).abs();
            for (sum, r) in overall.iter_mut().zip(&kept) {
                *sum += (r[1] - r[2]) / span / Metric::ALL.len() as f64;
            }
        }
        let test = paired_t_test(&overall, &vec![0.0; n])?;
        out.push(OverallImprovement {
            delay_ms,
            mean: mean(overall.iter().copied()),
            se: standard_error(&overall),
            test,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]

    use super::*;

    fn close(actual: f64, expected: f64) {
        assert!(
            (actual - expected).abs() <= 1e-12 * expected.abs().max(1.0),
            "{actual} is not {expected}"
        );
    }

    fn comparisons(m: usize) -> NonZeroUsize {
        NonZeroUsize::new(m).unwrap()
    }

    /// Three subjects, A = 2 levels, B = 3 levels; `DATA[s][i][j]`.
    ///
    /// ```text
    ///            A1: b1 b2 b3   A2: b1 b2 b3   subject mean
    ///   S1            1  2  3        2  4  6    3
    ///   S2            2  2  5        4  6  8    4.5
    ///   S3            3  5  4        3  5  7    4.5
    ///   cell means    2  3  4        3  5  7    grand mean 4
    /// ```
    ///
    /// A means 3, 5: SS_A = n·b·Σ(m − 4)² = 9·2 = 18.
    /// B means 2.5, 4, 5.5: SS_B = n·a·Σ(m − 4)² = 6·4.5 = 27.
    /// Cell − A − B + 4: ±0.5 in four cells, 0 in two: SS_AB = n·1 = 3.
    /// Subject × A means (2, 4), (3, 6), (4, 5); residuals 0, 0, ∓0.5,
    /// ±0.5: SS_AS = b·1 = 3. Subject × B means (1.5, 3, 4.5), (3, 4, 6.5),
    /// (3, 5, 5.5); residuals four of ±0.5: SS_BS = a·1 = 2.
    /// SS_total = 22 + 29 + 13 = 64, SS_S = a·b·Σ(m − 4)² = 6·1.5 = 9, so
    /// SS_ABS = 64 − 18 − 27 − 3 − 9 − 3 − 2 = 2.
    ///
    /// F_A = (18/1)/(3/2) = 12, F_B = (27/2)/(2/4) = 27,
    /// F_AB = (3/2)/(2/4) = 3. In closed form, P(F(1, 2) ≥ F) = 1 −
    /// √(F/(F + 2)) (F(1, 2) is t² with 2 df) and P(F(2, d) ≥ F) =
    /// (1 + 2F/d)^(−d/2): P_A = 1 − √(12/14), P_B = (2/29)² = 4/841,
    /// P_AB = (2/5)² = 0.16. statsmodels' `AnovaRM` gives the same
    /// (0.074180, 0.004756, 0.160000).
    fn data() -> Vec<Vec<Vec<f64>>> {
        vec![
            vec![vec![1.0, 2.0, 3.0], vec![2.0, 4.0, 6.0]],
            vec![vec![2.0, 2.0, 5.0], vec![4.0, 6.0, 8.0]],
            vec![vec![3.0, 5.0, 4.0], vec![3.0, 5.0, 7.0]],
        ]
    }

    #[test]
    fn two_way_anova_of_a_hand_computed_example() {
        let anova = rm_anova_two_way(&data()).unwrap();
        for (effect, ss, df, ss_error, df_error, f, p) in [
            (
                anova.a,
                18.0,
                1,
                3.0,
                2,
                12.0,
                1.0 - (12.0f64 / 14.0).sqrt(),
            ),
            (anova.b, 27.0, 2, 2.0, 4, 27.0, 4.0 / 841.0),
            (anova.ab, 3.0, 2, 2.0, 4, 3.0, 0.16),
        ] {
            close(effect.ss, ss);
            assert_eq!((effect.df, effect.df_error), (df, df_error));
            close(effect.ss_error, ss_error);
            close(effect.f, f);
            close(effect.p, p);
        }
    }

    /// A1 of [`data`]: level means 2, 3, 4 and subject means 2, 3, 4 about
    /// 3; SS = 3·2 = 6, SS_S = 3·2 = 6, SS_total = 5 + 6 + 5 = 16, so
    /// SS_error = 4; F = (6/2)/(4/4) = 3 and P(F(2, 4) ≥ 3) = (2/5)².
    #[test]
    fn one_way_anova_of_a_hand_computed_example() {
        let cells: Vec<Vec<f64>> = data().into_iter().map(|s| s[0].clone()).collect();
        let effect = rm_anova_one_way(&cells).unwrap();
        close(effect.ss, 6.0);
        close(effect.ss_error, 4.0);
        assert_eq!((effect.df, effect.df_error), (2, 4));
        close(effect.f, 3.0);
        close(effect.p, 0.16);
    }

    /// Differences 1, 2, 3: mean 2, sd 1, t = 2/(1/√3) = 2√3 with 2 df,
    /// whose two-sided P is 1 − |t|/√(t² + 2) = 1 − 2√3/√14.
    #[test]
    fn paired_t_test_in_closed_form() {
        let test = paired_t_test(&[2.0, 4.0, 6.0], &[1.0, 2.0, 3.0]).unwrap();
        assert_eq!((test.n, test.df), (3, 2));
        close(test.mean_difference, 2.0);
        close(test.t, 2.0 * 3.0f64.sqrt());
        close(test.p, 1.0 - 2.0 * 3.0f64.sqrt() / 14.0f64.sqrt());
        let reversed = paired_t_test(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]).unwrap();
        close(reversed.t, -test.t);
        close(reversed.p, test.p);
    }

    #[test]
    fn degenerate_differences_are_infinite_or_nan_not_a_panic() {
        let same = paired_t_test(&[1.0, 2.0], &[1.0, 2.0]).unwrap();
        assert!(same.t.is_nan() && same.p.is_nan());
        let shifted = paired_t_test(&[2.0, 3.0], &[1.0, 2.0]).unwrap();
        assert_eq!((shifted.t, shifted.p), (f64::INFINITY, 0.0));
    }

    #[test]
    fn tests_refuse_data_of_the_wrong_shape() {
        let mut ragged = data();
        ragged[2][1].pop();
        for cells in [ragged, data()[..1].to_vec(), vec![vec![vec![1.0]; 2]; 3]] {
            assert!(matches!(
                rm_anova_two_way(&cells),
                Err(StatsError::Shape(_))
            ));
        }
        let mut nan = data();
        nan[0][0][0] = f64::NAN;
        assert!(rm_anova_two_way(&nan).is_err());
        assert!(rm_anova_one_way(&[vec![1.0, 2.0]]).is_err());
        assert!(paired_t_test(&[1.0, 2.0], &[1.0]).is_err());
        assert!(paired_t_test(&[1.0], &[1.0]).is_err());
    }

    #[test]
    fn bonferroni_multiplies_and_caps_at_one() {
        close(bonferroni(0.01, comparisons(15)), 0.15);
        assert_eq!(bonferroni(0.2, comparisons(15)), 1.0);
        assert_eq!(bonferroni(0.04, comparisons(1)), 0.04);
        assert!(bonferroni(f64::NAN, comparisons(15)).is_nan());
        assert_eq!(all_pairs(6), 15);
        assert_eq!(all_pairs(1), 0);
    }

    #[test]
    fn improvement_is_signed_and_zero_where_not_significant() {
        // DC lost 8 against the baseline; PTGC won back 4 of it.
        assert_eq!(normalised_improvement(10.0, 6.0, 2.0, true), Some(0.5));
        // PTGC worse than DC: a negative improvement.
        assert_eq!(normalised_improvement(10.0, 14.0, 2.0, true), Some(-0.5));
        assert_eq!(normalised_improvement(10.0, 6.0, 2.0, false), Some(0.0));
        assert_eq!(normalised_improvement(2.0, 1.0, 2.0, true), None);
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
        }
    }

    #[test]
    fn a_participant_without_a_valid_run_in_a_cell_is_dropped() {
        let cells = [
            Cell::dc(Delay::Constant(0)),
            Cell::ptgc("ctra", Delay::Constant(400)),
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
            &Cell::dc(Delay::Named("radio".into())),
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

    /// Participants P1–P5 in DC at 0, 200, 400, 600 ms and PTGC at 200,
    /// 400, 600 ms, three repetitions, from a formula with a
    /// participant × task wobble; P5 never finished DC at 600 ms.
    fn study() -> Vec<RunRow> {
        let mut cells = vec![Cell::dc(Delay::Constant(0))];
        for d in [200, 400, 600] {
            cells.push(Cell::dc(Delay::Constant(d)));
            cells.push(Cell::ptgc("ctra", Delay::Constant(d)));
        }
        let mut rows = Vec::new();
        for p in 0..5u32 {
            for (c, cell) in cells.iter().enumerate() {
                let Delay::Constant(d) = cell.delay else {
                    unreachable!()
                };
                let delay_cost = if cell.control == ControlMode::Dc {
                    d as f64 / 20.0
                } else {
                    d as f64 / 80.0
                };
                for rep in 0..3 {
                    let wobble = f64::from((p * 7 + c as u32 * 3 + rep * 5) % 11) - 5.0;
                    let value = 100.0 + 4.0 * f64::from(p) + delay_cost + wobble;
                    let valid = !(p == 4 && cell == &Cell::dc(Delay::Constant(600)));
                    rows.push(row(&format!("P{}", p + 1), cell, rep, value, valid));
                }
            }
        }
        rows.push(row(
            "P1",
            &Cell::ptgc("mc", Delay::Constant(400)),
            0,
            1.0,
            true,
        ));
        rows.push(row(
            "P1",
            &Cell::dc(Delay::Named("radio".into())),
            0,
            1.0,
            true,
        ));
        rows
    }

    #[test]
    fn analysis_is_the_tests_of_the_participants_kept() {
        let rows = study();
        let analysis = Analysis::new(&rows, "ctra").unwrap();
        assert_eq!(analysis.delays_ms, [200, 400, 600]);
        // All pairs of 0, 200, 400, 600 ms.
        assert_eq!(analysis.comparisons, 6);
        assert_eq!(
            analysis.counts,
            Counts {
                records: 5 * 7 * 3,
                valid: 5 * 7 * 3 - 3,
                used: 4 * 7 * 3,
                outside_design: 2,
            }
        );
        assert_eq!(analysis.participants, ["P1", "P2", "P3", "P4"]);
        assert_eq!(analysis.dropped.len(), 1);
        assert_eq!(analysis.dropped[0].participant, "P5");

        let cells: Vec<Cell> = [0, 200, 400, 600]
            .into_iter()
            .map(|d| Cell::dc(Delay::Constant(d)))
            .chain(
                [200, 400, 600]
                    .into_iter()
                    .map(|d| Cell::ptgc("ctra", Delay::Constant(d))),
            )
            .collect();
        let means = participant_means(&rows, Metric::Se, &cells);
        let se = &analysis.metrics.se;
        let two_way: Vec<Vec<Vec<f64>>> = means
            .means
            .iter()
            .map(|m| vec![m[1..4].to_vec(), m[4..7].to_vec()])
            .collect();
        let anova = rm_anova_two_way(&two_way).unwrap();
        assert_eq!(
            (se.control, se.delay, se.interaction),
            (anova.a, anova.b, anova.ab)
        );
        let one_way: Vec<Vec<f64>> = means.means.iter().map(|m| m[..4].to_vec()).collect();
        assert_eq!(se.dc_one_way, rm_anova_one_way(&one_way).unwrap());
        assert_eq!(se.baseline_mean, mean(means.column(0)));

        let at_600 = paired_t_test(&means.column(0), &means.column(3)).unwrap();
        let row_600 = se.baseline[2];
        assert_eq!(row_600.delay_ms, 600);
        // 0 ms − 600 ms: DC is worse at 600 ms, so negative.
        assert!(row_600.mean_difference < 0.0);
        assert_eq!((row_600.t, row_600.p), (at_600.t, at_600.p));
        assert_eq!(row_600.p_bonferroni, bonferroni(at_600.p, comparisons(6)));

        let pair = se.lsd[2];
        let lsd = paired_t_test(&means.column(3), &means.column(6)).unwrap();
        assert_eq!((pair.t, pair.p), (lsd.t, lsd.p));
        assert_eq!(pair.mean_dc, mean(means.column(3)));
        assert_eq!(pair.se_ptgc, standard_error(&means.column(6)));
        assert!(se.lsd_protected && pair.significant);

        let column = &analysis.improvement[2];
        assert_eq!(
            *column.metrics.get(Metric::Se),
            normalised_improvement(pair.mean_dc, pair.mean_ptgc, se.baseline_mean, true)
        );
        // The metrics are multiples of one value, so the improvements agree.
        let overall = column.overall.unwrap();
        close(overall, column.metrics.tct.unwrap());
        assert!(overall > 0.0);

        let json = serde_json::to_value(&analysis).unwrap();
        assert_eq!(json["metrics"]["d2c"]["lsd"][0]["delay_ms"], 200);
        assert_eq!(json["dropped"][0]["missing"][0]["cell"]["control"], "dc");

        let three = Analysis::with_comparisons(&rows, "ctra", comparisons(3)).unwrap();
        assert_eq!(
            three.metrics.se.baseline[2].p_bonferroni,
            bonferroni(at_600.p, comparisons(3))
        );
    }

    #[test]
    fn analysis_refuses_runs_that_are_not_the_design() {
        let rows = study();
        assert!(matches!(
            Analysis::new(&rows, "mc"),
            Err(StatsError::Design(_))
        ));
        let no_baseline: Vec<RunRow> = rows
            .iter()
            .filter(|r| r.delay_ms != Delay::Constant(0))
            .cloned()
            .collect();
        assert!(matches!(
            Analysis::new(&no_baseline, "ctra"),
            Err(StatsError::Design(_))
        ));
        let one_left: Vec<RunRow> = rows
            .iter()
            .filter(|r| r.participant == "P1" || r.participant == "P5")
            .cloned()
            .collect();
        let error = Analysis::new(&one_left, "ctra").unwrap_err();
        assert!(matches!(
            error,
            StatsError::TooFewParticipants { used: 1, .. }
        ));
        assert_eq!(
            error.to_string(),
            "1 participant(s) with a valid run in every task, at least 2 needed; \
             dropped: P5: no valid run in DC at 600 ms (3 runs, all invalid)"
        );
    }

    #[test]
    fn the_overall_improvement_per_participant_uses_the_groups_denominators() {
        // Every metric the same value: (participant, control, delay, value).
        let table = [
            ("P1", ControlMode::Dc, 0, 100.0),
            ("P2", ControlMode::Dc, 0, 110.0),
            ("P1", ControlMode::Dc, 400, 200.0),
            ("P2", ControlMode::Dc, 400, 210.0),
            ("P1", ControlMode::Ptgc, 400, 150.0),
            ("P2", ControlMode::Ptgc, 400, 170.0),
            ("P1", ControlMode::Dc, 800, 300.0),
            ("P2", ControlMode::Dc, 800, 330.0),
            ("P1", ControlMode::Ptgc, 800, 250.0),
            ("P2", ControlMode::Ptgc, 800, 281.0),
        ];
        let rows: Vec<RunRow> = table
            .iter()
            .map(|&(participant, control, delay, v)| RunRow {
                participant: participant.to_owned(),
                control,
                predictor: (control == ControlMode::Ptgc).then(|| "ctra".to_owned()),
                delay_ms: Delay::Constant(delay),
                repetition: 0,
                tct_s: v,
                d2c_m2: v,
                se_deg: v,
                valid: true,
            })
            .collect();
        let analysis = Analysis::new(&rows, "ctra").unwrap();
        let overall = overall_by_participant(&rows, &analysis).unwrap();
        assert_eq!(overall.len(), 2);
        // At 400 ms the span is |205 − 105| = 100: P1 0.5, P2 0.4.
        let at400 = &overall[0];
        assert_eq!(at400.delay_ms, 400);
        assert!((at400.mean - 0.45).abs() < 1e-12, "{at400:?}");
        assert!((at400.se - 0.05).abs() < 1e-12, "{at400:?}");
        assert!((at400.test.t - 9.0).abs() < 1e-9, "{at400:?}");
    }
}
