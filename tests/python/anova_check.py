"""The user study's statistics, independently of ptgc_lab::stats.

Usage: anova_check.py RUNS_CSV PREDICTOR COMPARISONS

Reads runs.csv with pandas, keeps the design of the paper (DC at 0 ms; DC
and PTGC with PREDICTOR at every constant delay above 0 at which PTGC with
PREDICTOR was driven), averages each participant's valid runs of each task,
drops the participants without a valid run in some task, and runs
statsmodels' AnovaRM (two-way Control x Delay, and one-way over DC's levels)
and scipy.stats.ttest_rel (each DC delay against 0 ms, Bonferroni over
COMPARISONS; DC against PTGC at each delay). Prints the results as JSON.
"""

import json
import sys

import pandas as pd
from scipy import stats
from statsmodels.stats.anova import AnovaRM

METRICS = {"tct": "tct_s", "d2c": "d2c_m2", "se": "se_deg"}


def design(runs, predictor):
    """The runs of the design's tasks, with an integer delay; the delays."""
    constant = runs[runs.delay_ms.str.fullmatch(r"[0-9]+")].copy()
    constant["delay"] = constant.delay_ms.astype(int)
    is_ptgc = (constant.control == "ptgc") & (constant.predictor == predictor)
    delays = sorted(d for d in constant[is_ptgc].delay.unique() if d > 0)
    is_dc = (constant.control == "dc") & constant.delay.isin([0] + delays)
    in_design = (is_ptgc & constant.delay.isin(delays)) | is_dc
    return constant[in_design], delays


def participant_means(runs, tasks):
    """Each participant's mean over their valid runs of each task (columns
    (control, delay)); the participants with a mean in every task; the
    others with the tasks they lack."""
    valid = runs[runs.valid]
    means = valid.groupby(["participant", "control", "delay"])[list(METRICS.values())].mean()
    participants = list(runs.participant.unique())
    wide = means.unstack(["control", "delay"]).reindex(index=participants)
    kept, dropped = [], {}
    for participant in participants:
        row = wide.loc[participant, METRICS["tct"]]
        missing = [task for task in tasks if pd.isna(row.get(task))]
        if missing:
            dropped[participant] = [[control, int(delay)] for control, delay in missing]
        else:
            kept.append(participant)
    return means.reset_index(), kept, dropped


def effect(table, name):
    row = table.loc[name]
    return {
        "f": float(row["F Value"]),
        "df": int(row["Num DF"]),
        "df_error": int(row["Den DF"]),
        "p": float(row["Pr > F"]),
    }


def column(means, metric, control, delay, participants):
    cell = means[(means.control == control) & (means.delay == delay)]
    return cell.set_index("participant").loc[participants, metric].to_numpy()


def analyse_metric(means, metric, delays, participants, comparisons):
    kept = means[means.participant.isin(participants)]
    two_way = kept[kept.delay.isin(delays)]
    table = AnovaRM(two_way, metric, "participant", within=["control", "delay"]).fit().anova_table
    dc = kept[kept.control == "dc"]
    one_way = AnovaRM(dc, metric, "participant", within=["delay"]).fit().anova_table
    base = column(means, metric, "dc", 0, participants)
    baseline = []
    lsd = []
    for delay in delays:
        level = column(means, metric, "dc", delay, participants)
        test = stats.ttest_rel(base, level)
        baseline.append(
            {
                "delay_ms": int(delay),
                "mean_difference": float((base - level).mean()),
                "t": float(test.statistic),
                "p": float(test.pvalue),
                "p_bonferroni": min(float(test.pvalue) * comparisons, 1.0),
            }
        )
        ptgc = column(means, metric, "ptgc", delay, participants)
        test = stats.ttest_rel(level, ptgc)
        lsd.append(
            {
                "delay_ms": int(delay),
                "mean_dc": float(level.mean()),
                "mean_ptgc": float(ptgc.mean()),
                "t": float(test.statistic),
                "p": float(test.pvalue),
            }
        )
    return {
        "control": effect(table, "control"),
        "delay": effect(table, "delay"),
        "interaction": effect(table, "control:delay"),
        "dc_one_way": effect(one_way, "delay"),
        "baseline": baseline,
        "lsd": lsd,
    }


def main():
    path, predictor, comparisons = sys.argv[1], sys.argv[2], int(sys.argv[3])
    # Every field as text, so that an empty predictor stays "" and a
    # delay label stays a label; the metrics ("NaN" too) become floats.
    runs = pd.read_csv(path, dtype=str, keep_default_na=False)
    for name in METRICS.values():
        runs[name] = runs[name].astype(float)
    runs["valid"] = runs.valid.map({"true": True, "false": False})
    runs_in_design, delays = design(runs, predictor)
    tasks = [("dc", 0)] + [("dc", d) for d in delays] + [("ptgc", d) for d in delays]
    means, participants, dropped = participant_means(runs_in_design, tasks)
    used = runs_in_design[runs_in_design.valid & runs_in_design.participant.isin(participants)]
    result = {
        "delays_ms": [int(d) for d in delays],
        "records": len(runs_in_design),
        "valid": int(runs_in_design.valid.sum()),
        "used": len(used),
        "participants": participants,
        "dropped": dropped,
        "metrics": {
            name: analyse_metric(means, metric, delays, participants, comparisons)
            for name, metric in METRICS.items()
        },
    }
    json.dump(result, sys.stdout, allow_nan=False)


if __name__ == "__main__":
    main()
