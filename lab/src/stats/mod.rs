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

//!
//! Its parts: the runs.csv format is `station_core::runs`'s, re-exported
//! here; `design` is the study's vocabulary (values per metric, the
//! participants' means per task and who was dropped); `inference` is the
//! general maths (RM-ANOVA, paired t, Bonferroni); `analysis` is the
//! paper's analysis built from both.

mod analysis;
mod design;
mod inference;

pub use analysis::{
    Analysis, BaselineComparison, Counts, Improvement, LsdPair, MetricAnalysis, OverallImprovement,
    normalised_improvement, overall_by_participant,
};
pub use design::{
    Dropped, MissingCell, ParticipantMeans, PerMetric, participant_means, valid_spread,
};
pub use inference::{
    Effect, PairedT, TwoWayAnova, all_pairs, bonferroni, paired_t_test, rm_anova_one_way,
    rm_anova_two_way,
};
pub use station_core::runs::{
    Cell, DelayError, Metric, RUNS_HEADER, RunRow, RunsError, TaskDelay, read_runs, write_runs,
};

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

/// What the tests of the parts share.
#[cfg(test)]
mod testing {
    #![allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]

    use std::num::NonZeroUsize;

    use super::{Cell, RunRow};

    pub(super) fn close(actual: f64, expected: f64) {
        assert!(
            (actual - expected).abs() <= 1e-12 * expected.abs().max(1.0),
            "{actual} is not {expected}"
        );
    }

    pub(super) fn comparisons(m: usize) -> NonZeroUsize {
        NonZeroUsize::new(m).unwrap()
    }

    pub(super) fn row(
        participant: &str,
        cell: &Cell,
        repetition: u32,
        value: f64,
        valid: bool,
    ) -> RunRow {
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
}
