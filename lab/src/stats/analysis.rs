//! The paper's analysis of a study's runs: Tables III–VII and Fig. 10–11.

use std::collections::BTreeSet;
use std::num::NonZeroUsize;

use protocol::ControlMode;
use serde::Serialize;

use super::inference::{mean, standard_error};
use super::*;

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
        let cells: Vec<Cell> = std::iter::once(Cell::dc(TaskDelay::Constant(0)))
            .chain(delays_ms.iter().map(|&d| Cell::dc(TaskDelay::Constant(d))))
            .chain(
                delays_ms
                    .iter()
                    .map(|&d| Cell::ptgc(predictor, TaskDelay::Constant(d))),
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
            TaskDelay::Constant(ms) if ms > 0 => Some(ms),
            _ => None,
        })
        .collect();
    if delays.len() < 2 {
        return Err(StatsError::Design(format!(
            "PTGC with `{predictor}` at {} constant delay(s) above 0 ms, at least 2 needed",
            delays.len()
        )));
    }
    let baseline = Cell::dc(TaskDelay::Constant(0));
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
            Cell::dc(TaskDelay::Constant(0)),
            Cell::dc(TaskDelay::Constant(delay_ms)),
            Cell::ptgc(&analysis.predictor, TaskDelay::Constant(delay_ms)),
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
    use crate::stats::testing::{close, comparisons, row};

    #[test]
    fn improvement_is_signed_and_zero_where_not_significant() {
        // DC lost 8 against the baseline; PTGC won back 4 of it.
        assert_eq!(normalised_improvement(10.0, 6.0, 2.0, true), Some(0.5));
        // PTGC worse than DC: a negative improvement.
        assert_eq!(normalised_improvement(10.0, 14.0, 2.0, true), Some(-0.5));
        assert_eq!(normalised_improvement(10.0, 6.0, 2.0, false), Some(0.0));
        assert_eq!(normalised_improvement(2.0, 1.0, 2.0, true), None);
    }

    /// Participants P1–P5 in DC at 0, 200, 400, 600 ms and PTGC at 200,
    /// 400, 600 ms, three repetitions, from a formula with a
    /// participant × task wobble; P5 never finished DC at 600 ms.
    fn study() -> Vec<RunRow> {
        let mut cells = vec![Cell::dc(TaskDelay::Constant(0))];
        for d in [200, 400, 600] {
            cells.push(Cell::dc(TaskDelay::Constant(d)));
            cells.push(Cell::ptgc("ctra", TaskDelay::Constant(d)));
        }
        let mut rows = Vec::new();
        for p in 0..5u32 {
            for (c, cell) in cells.iter().enumerate() {
                let TaskDelay::Constant(d) = cell.delay else {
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
                    let valid = !(p == 4 && cell == &Cell::dc(TaskDelay::Constant(600)));
                    rows.push(row(&format!("P{}", p + 1), cell, rep, value, valid));
                }
            }
        }
        rows.push(row(
            "P1",
            &Cell::ptgc("mc", TaskDelay::Constant(400)),
            0,
            1.0,
            true,
        ));
        rows.push(row(
            "P1",
            &Cell::dc(TaskDelay::Named("radio".into())),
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
            .map(|d| Cell::dc(TaskDelay::Constant(d)))
            .chain(
                [200, 400, 600]
                    .into_iter()
                    .map(|d| Cell::ptgc("ctra", TaskDelay::Constant(d))),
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
            .filter(|r| r.delay_ms != TaskDelay::Constant(0))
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
                delay_ms: TaskDelay::Constant(delay),
                repetition: 0,
                tct_s: v,
                d2c_m2: v,
                se_deg: v,
                valid: true,
                collisions: None,
                emergency_brakes: None,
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
