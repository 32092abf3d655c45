"""The statistics of the tuner comparison: is a tuner's lead over another beyond the seed noise?

A stochastic tuner (Optuna, RL) gives one held-out worst |e|/w1 per seed; a deterministic one (the
paper's gains, the hand set) one value whatever the seed. Per tuner and condition the headline figure
is the median over seeds with a bootstrap 95 % confidence interval (scipy.stats.bootstrap, a fixed
generator: the interval is a function of the per-seed values alone). Two tuners are compared by a
two-sided test at ALPHA, Holm-corrected over the pairs of a condition:
- both stochastic: Mann-Whitney U (independent seeds);
- one deterministic: the Wilcoxon signed-rank test of the other's seeds against its value;
- both deterministic: decided when their values differ (nothing random is left to test);
and medians closer than RESOLUTION are tied whatever the test says.
A tuner's rank is 1 + the number of tuners significantly better than it; tuners not separated by the
test are tied. `conclusions` turns that into the sentences the README may state, and `supported`
checks a stated claim against per-seed data (tests/test_verdict.py holds the README to it).
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from scipy import stats

ALPHA = 0.05
# Medians closer than this (of the bound) are a tie whatever the test says: no user would choose between
# them, and floating point on another machine moves a deterministic tuner by less than this, not more.
RESOLUTION = 0.005
BOOTSTRAP_RESAMPLES = 4000
FIGURE = "worst_held_out"  # the judged figure: held-out worst |e|/w1 after t_u, lower is better


def median_interval(values, confidence: float = 0.95) -> tuple[float, float, float]:
    """(median, low, high): the median over seeds and its percentile-bootstrap interval; one value, or
    values all equal, is its own interval."""
    x = np.asarray(values, dtype=float)
    median = float(np.median(x))
    if x.size < 2 or np.all(x == x[0]):
        return median, median, median
    ci = stats.bootstrap(
        (x,),
        np.median,
        n_resamples=BOOTSTRAP_RESAMPLES,
        confidence_level=confidence,
        method="percentile",
        random_state=np.random.default_rng(0),
    ).confidence_interval
    return median, float(ci.low), float(ci.high)


def p_value(a, b) -> float:
    """Two-sided p-value that two tuners' per-seed figures come from the same distribution."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size == 1 and b.size == 1:
        return 0.0 if a[0] != b[0] else 1.0
    if a.size == 1 or b.size == 1:
        seeds, value = (b, a[0]) if a.size == 1 else (a, b[0])
        diff = seeds - value
        if not np.any(diff):
            return 1.0
        return float(stats.wilcoxon(diff, zero_method="zsplit", alternative="two-sided").pvalue)
    return float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)


def holm(p_values: dict) -> dict:
    """Holm's step-down adjustment of a family of p-values (keys kept)."""
    order = sorted(p_values, key=p_values.get)
    adjusted, running = {}, 0.0
    for i, key in enumerate(order):
        running = max(running, min(1.0, (len(order) - i) * p_values[key]))
        adjusted[key] = running
    return adjusted


def pairwise(per_tuner: dict[str, list[float]]) -> dict[tuple[str, str], float]:
    """Holm-adjusted p-values for every pair of tuners (both orders as keys); a pair whose medians lie
    within RESOLUTION is given p = 1 (a tie)."""
    raw = {
        (a, b): 1.0
        if abs(np.median(per_tuner[a]) - np.median(per_tuner[b])) < RESOLUTION
        else p_value(per_tuner[a], per_tuner[b])
        for a, b in combinations(sorted(per_tuner), 2)
    }
    adjusted = holm(raw) if raw else {}
    return {**adjusted, **{(b, a): p for (a, b), p in adjusted.items()}}


def ranking(per_tuner: dict[str, list[float]]) -> dict[str, dict]:
    """Per tuner: median, interval, rank (1 + tuners significantly better) and the tuners it ties with."""
    p = pairwise(per_tuner)
    summary = {t: median_interval(v) for t, v in per_tuner.items()}
    out = {}
    for tuner, (median, low, high) in summary.items():
        others = [o for o in per_tuner if o != tuner]
        better = [o for o in others if p[tuner, o] < ALPHA and summary[o][0] < median]
        tied = sorted(o for o in others if p[tuner, o] >= ALPHA)
        out[tuner] = {"median": median, "ci_low": low, "ci_high": high, "rank": 1 + len(better), "tied_with": tied}
    return out


def per_tuner_values(rows: list[dict], variant: str, figure: str = FIGURE) -> dict[str, list[float]]:
    """{tuner: [figure per seed]} of one condition, from per-seed rows (per_seed.csv or per_seed_rows)."""
    values: dict[str, list[float]] = {}
    for r in rows:
        if r["variant"] == variant:
            values.setdefault(r["tuner"], []).append(float(r[figure]))
    return values


def supported(rows: list[dict], variant: str, better: str, worse: str, figure: str = FIGURE) -> tuple[bool, str]:
    """Whether per-seed data supports "`better` beats `worse` on `variant`" (lower median, Holm-adjusted
    p < ALPHA over the condition's tuners), and the evidence in words."""
    values = per_tuner_values(rows, variant, figure)
    missing = [t for t in (better, worse) if t not in values]
    if missing:
        return False, f"no per-seed rows of {missing} on the {variant} plant"
    p = pairwise(values)[better, worse]
    a, b = median_interval(values[better]), median_interval(values[worse])
    holds = a[0] < b[0] and p < ALPHA
    return holds, f"on the {variant} plant {better} vs {worse}: {_evidence(values, better, worse, p)}"


def _evidence(values: dict, a: str, b: str, p: float) -> str:
    figures = f"{_figure(median_interval(values[a]))} vs {_figure(median_interval(values[b]))}"
    if len(values[a]) == len(values[b]) == 1:
        return f"{figures}, both deterministic"
    return f"{figures}, p = {p:.2g}"


def _figure(m: tuple[float, float, float]) -> str:
    return f"{m[0]:.3f}" if m[1] == m[2] else f"{m[0]:.3f} [{m[1]:.3f}-{m[2]:.3f}]"


def conclusions(rows: list[dict], variants, figure: str = FIGURE) -> list[str]:
    """The comparison's verdict per condition in sentences: the leaders (rank 1, ties included), then
    every significant lead of one tuner over another, with medians, intervals and p-values."""
    lines = []
    for variant in variants:
        values = per_tuner_values(rows, variant, figure)
        if not values:
            continue
        ranks = ranking(values)
        p = pairwise(values)
        order = sorted(ranks, key=lambda t: ranks[t]["median"])
        leaders = [t for t in order if ranks[t]["rank"] == 1]
        seeds = max(len(v) for v in values.values())
        lines.append(
            f"{variant}: leading {', '.join(f'{t} {_figure(median_interval(values[t]))}' for t in leaders)}"
            f" (held-out worst |e|/w1, median [95 % CI] over up to {seeds} seeds; "
            + ("tied: no test separates them" if len(leaders) > 1 else "ahead of every other tuner")
            + ")"
        )
        for i, a in enumerate(order):
            for b in order[i + 1 :]:
                if p[a, b] < ALPHA:
                    lines.append(f"{variant}: {a} beats {b} ({_evidence(values, a, b, p[a, b])})")
    return lines
