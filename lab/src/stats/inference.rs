//! General inference on repeated measures: the one- and two-way RM-ANOVA,
//! the paired t-test and the Bonferroni adjustment.

use std::num::NonZeroUsize;

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, FisherSnedecor, StudentsT};

use super::StatsError;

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

pub(super) fn mean(values: impl IntoIterator<Item = f64>) -> f64 {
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
pub(super) fn standard_error(values: &[f64]) -> f64 {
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]

    use super::*;
    use crate::stats::testing::{close, comparisons};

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
}
