"""The paper's statistics (§IV-B, §IV-C) and the sensitivity analyses the paper lacks.

Every public function takes a long DataFrame plus the names of the columns to use and returns a
new DataFrame (pingouin style); the input is never modified. Test functions return one row per
test with the columns of `TEST_COLUMNS`: the statistic, the p-value, the number of units, a
rank-biserial effect size and, in `method`, the exact scipy call (method, zero_method,
alternative, correction) that produced the p-value. Degenerate inputs (no pairs, every
difference zero, every value tied, too few units) give NaN with the reason in `note`, never an
exception.

Conventions
- Wilcoxon signed-rank on d = a - b. `statistic` is W = min(R+, R-) (scipy's two-sided
  convention); `effect_size` is the matched-pairs rank-biserial r = (R+ - R-) / (R+ + R-), in
  [-1, 1], negative when a tends to be smaller than b (Kerby 2014). Zero differences are dropped
  (zero_method="wilcox", scipy's default and what the paper's scipy call would have used).
- Mann-Whitney U on samples x (= a) and y (= b). `statistic` is U_x, the U of the first sample
  (scipy's convention); `effect_size` is the rank-biserial r = 2 U_x / (n_x n_y) - 1
  = P(x > y) - P(x < y), negative when a tends to be smaller.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
import scipy
import scipy.stats as ss

from ilsa.exceptions import DataError

WILCOXON_EXACT_MAX_N = 50
"""Largest n (non-zero differences) for the exact signed-rank null distribution; scipy's own
`method='auto'` switches to the normal approximation above 50 (scipy.stats.wilcoxon docs)."""

PERMUTATION_MAX_N = 13
"""With ties, the exact conditional p-value (all 2**n sign assignments enumerated) is used up to this
many non-zero differences; the same bound scipy's `method='auto'` uses for its permutation test
(2**13 = 8192 <= 9999 resamples, so that test is exhaustive too; scipy.stats.wilcoxon docs)."""

PERMUTATION_RESAMPLES = 9999
"""`scipy.stats.PermutationMethod` default; >= 2**PERMUTATION_MAX_N so enumeration is exhaustive."""

MWU_EXACT_MAX_N = 30
"""Largest sample size (each group) for the exact Mann-Whitney U distribution without ties. scipy's
'auto' uses 8; the exact recursion is still instant at 30 x 30, and the paper's groups have 10."""

MIN_UNITS = 2
"""Fewer non-zero differences (Wilcoxon) or observations per group (Mann-Whitney) than this give NaN."""

ALPHA = 0.05
"""Significance level used only for the 'smallest attainable p' warning in `note`."""

TEST_COLUMNS: list[str] = [
    "procedure",
    "comparison",
    "statistic_name",
    "statistic",
    "p_value",
    "n",
    "n_a",
    "n_b",
    "effect_size_name",
    "effect_size",
    "mean_a",
    "mean_b",
    "median_a",
    "median_b",
    "method",
    "note",
    "library_versions",
]
"""Columns of every test row, in order (callers prepend their own keys such as `task`, `item`)."""


def library_versions() -> str:
    """The versions of the libraries that computed the statistics, as one string. pingouin is not
    among them: it is the tests' independent oracle (RBC, Holm), and importing it would cost the
    command half a second."""
    return f"scipy={scipy.__version__}; numpy={np.__version__}; pandas={pd.__version__}"


def _check_columns(data: pd.DataFrame, columns: Sequence[str]) -> None:
    missing = [c for c in columns if c not in data.columns]
    if missing:
        raise DataError(f"missing column(s) {', '.join(missing)}; available: {', '.join(map(str, data.columns))}")


def _empty_row(test: str, comparison: str, statistic_name: str, effect_size_name: str) -> dict:
    row = {c: np.nan for c in TEST_COLUMNS}
    row.update(
        procedure=test,
        comparison=comparison,
        statistic_name=statistic_name,
        effect_size_name=effect_size_name,
        method="",
        note="",
        library_versions=library_versions(),
        n=0,
        n_a=0,
        n_b=0,
    )
    return row


# ---------------------------------------------------------------------------------------------
# Effect sizes (pure functions on arrays)
# ---------------------------------------------------------------------------------------------


DIFF_DECIMALS = 9
"""Paired differences are rounded to 1e-9 before ranking. Completion times are sums of control
steps and carry float noise of about 1e-11 s (50.150000000015325): two differences of the same
number of steps then differ in their last bits, so ties (and the choice of the tie-corrected
method) would be missed. No measured quantity here has meaningful digits below 1e-9."""


def signed_rank_sums(d: np.ndarray) -> tuple[float, float, int]:
    """R+ and R- of the differences d (n,), zeros dropped, average ranks for ties; and the
    number of non-zero differences."""
    d = np.asarray(d, dtype=float)
    d = d[d != 0]
    if d.size == 0:
        return 0.0, 0.0, 0
    ranks = ss.rankdata(np.abs(d), method="average")
    return float(ranks[d > 0].sum()), float(ranks[d < 0].sum()), int(d.size)


def rank_biserial_paired(d: np.ndarray) -> float:
    """Matched-pairs rank-biserial r = (R+ - R-) / (R+ + R-) of differences d (n,); NaN if all zero."""
    r_plus, r_minus, n = signed_rank_sums(d)
    if n == 0:
        return float("nan")
    return (r_plus - r_minus) / (r_plus + r_minus)


def rank_biserial_independent(x: np.ndarray, y: np.ndarray) -> float:
    """Rank-biserial r = P(x > y) - P(x < y) of two samples x (n_x,), y (n_y,) (= 2 U_x/(n_x n_y) - 1)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.size == 0 or y.size == 0:
        return float("nan")
    diff = x[:, None] - y[None, :]  # (n_x, n_y)
    return float((np.count_nonzero(diff > 0) - np.count_nonzero(diff < 0)) / diff.size)


def signed_rank_exact_conditional_p(d: np.ndarray, alternative: str = "two-sided") -> float:
    """Exact conditional p-value of the signed-rank statistic R+ for differences d (n,) with ties
    and/or zeros: zeros dropped, average ranks of |d| kept fixed, all 2**n sign assignments
    enumerated (n <= PERMUTATION_MAX_N). Two-sided p = min(1, 2 min(P(T >= t), P(T <= t))), the
    definition of `scipy.stats.permutation_test`, so this equals
    `scipy.stats.wilcoxon(..., method=PermutationMethod())` at a fraction of its cost."""
    d = np.asarray(d, dtype=float)
    d = d[d != 0]
    n = d.size
    if n == 0:
        return float("nan")
    if n > PERMUTATION_MAX_N:
        raise ValueError(f"exact enumeration is limited to n <= {PERMUTATION_MAX_N}, got {n}")
    ranks = ss.rankdata(np.abs(d), method="average")  # (n,)
    t_obs = float(ranks[d > 0].sum())
    signs = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1  # (2**n, n): every sign pattern
    null = signs @ ranks  # (2**n,) R+ under each pattern
    tol = 1e-9 * max(1.0, abs(t_obs))  # ranks are multiples of 1/2: the sums are exact up to rounding
    greater = float(np.mean(null >= t_obs - tol))
    less = float(np.mean(null <= t_obs + tol))
    if alternative == "greater":
        return greater
    if alternative == "less":
        return less
    return min(1.0, 2.0 * min(greater, less))


# ---------------------------------------------------------------------------------------------
# Array-level tests
# ---------------------------------------------------------------------------------------------


def wilcoxon_arrays(
    a: np.ndarray, b: np.ndarray, *, alternative: str = "two-sided", comparison: str = "a vs b"
) -> dict:
    """Wilcoxon signed-rank test of paired samples a (n,), b (n,) (d = a - b, rounded to
    `DIFF_DECIMALS`); one test row.

    Method (recorded in `method`): zero differences are dropped (zero_method='wilcox'); then the
    exact null distribution when the n non-zero |d| have no ties and n <= WILCOXON_EXACT_MAX_N;
    the exact conditional distribution (`signed_rank_exact_conditional_p`) when they have ties
    and n <= PERMUTATION_MAX_N; otherwise the tie-corrected normal approximation without
    continuity correction.
    """
    row = _empty_row("wilcoxon_signed_rank", comparison, "W", "rank_biserial")
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise DataError(f"paired samples differ in length: {a.size} vs {b.size}")
    keep = ~(np.isnan(a) | np.isnan(b))
    a, b = a[keep], b[keep]
    d = np.round(a - b, DIFF_DECIMALS)  # float noise must not hide tied (or zero) differences
    r_plus, r_minus, n_nonzero = signed_rank_sums(d)
    n_zero = int(d.size - n_nonzero)
    row.update(n=int(d.size), n_a=int(a.size), n_b=int(b.size))
    if d.size:
        row.update(mean_a=float(a.mean()), mean_b=float(b.mean()), median_a=float(np.median(a)), median_b=float(np.median(b)))
    notes = []
    if n_zero:
        notes.append(f"{n_zero} zero difference(s) dropped (zero_method='wilcox')")
    if d.size == 0:
        row["note"] = "no complete pairs"
        return row
    if n_nonzero == 0:
        row["note"] = f"all {d.size} differences are zero: the test is undefined"
        return row
    if n_nonzero < MIN_UNITS:
        row["note"] = "; ".join(notes + [f"only {n_nonzero} non-zero difference(s); need >= {MIN_UNITS}"])
        return row
    ties = bool(np.unique(np.abs(d[d != 0])).size < n_nonzero)
    if not ties and n_nonzero <= WILCOXON_EXACT_MAX_N:
        method_arg: object = "exact"
        method_txt = "method='exact'"
        # The smallest two-sided exact p attainable with n pairs is 2 / 2**n.
        p_min = min(1.0, 2.0 / 2.0**n_nonzero) if alternative == "two-sided" else 1.0 / 2.0**n_nonzero
        if p_min > ALPHA:
            notes.append(f"smallest attainable p with n={n_nonzero} is {p_min:.4g} > {ALPHA}")
    elif n_nonzero <= PERMUTATION_MAX_N:
        # the smallest p these tied ranks allow: every difference on the side the test looks for
        extreme = np.abs(d[d != 0]) * (-1.0 if alternative == "less" else 1.0)
        p_min = signed_rank_exact_conditional_p(extreme, alternative)
        if p_min > ALPHA:
            notes.append(f"smallest attainable p with n={n_nonzero} (tied ranks) is {p_min:.4g} > {ALPHA}")
        row.update(
            statistic=float(min(r_plus, r_minus)) if alternative == "two-sided" else float(r_plus),
            p_value=signed_rank_exact_conditional_p(d, alternative),
            effect_size=(r_plus - r_minus) / (r_plus + r_minus),
            method=(
                f"exact conditional signed-rank test (ties present): all 2**{n_nonzero} sign assignments of the "
                f"average ranks enumerated, zero_method='wilcox', alternative='{alternative}'; equals "
                f"scipy.stats.wilcoxon(d, method=PermutationMethod(n_resamples={PERMUTATION_RESAMPLES}), zero_method='wilcox')"
            ),
            note="; ".join(notes),
        )
        return row
    else:
        method_arg = "asymptotic"
        method_txt = "method='asymptotic' (normal approximation, tie-corrected)"
    res = ss.wilcoxon(d, zero_method="wilcox", correction=False, alternative=alternative, method=method_arg)
    row.update(
        statistic=float(min(r_plus, r_minus)) if alternative == "two-sided" else float(r_plus),
        p_value=float(res.pvalue),
        effect_size=(r_plus - r_minus) / (r_plus + r_minus),
        method=f"scipy.stats.wilcoxon(d = round(a - b, 9), {method_txt}, zero_method='wilcox', correction=False, alternative='{alternative}')",
        note="; ".join(notes),
    )
    return row


def mannwhitney_arrays(
    x: np.ndarray, y: np.ndarray, *, alternative: str = "two-sided", comparison: str = "a vs b"
) -> dict:
    """Mann-Whitney U test of independent samples x (n_x,), y (n_y,); one test row.

    Method (recorded): exact U distribution when there are no ties and both n <= MWU_EXACT_MAX_N;
    otherwise the tie-corrected normal approximation with continuity correction.
    """
    row = _empty_row("mann_whitney_u", comparison, "U", "rank_biserial")
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    row.update(n=int(x.size + y.size), n_a=int(x.size), n_b=int(y.size))
    if x.size:
        row.update(mean_a=float(x.mean()), median_a=float(np.median(x)))
    if y.size:
        row.update(mean_b=float(y.mean()), median_b=float(np.median(y)))
    if x.size < MIN_UNITS or y.size < MIN_UNITS:
        row["note"] = f"too few observations (n_a={x.size}, n_b={y.size}); need >= {MIN_UNITS} per group"
        return row
    pooled = np.concatenate([x, y])
    if np.all(pooled == pooled[0]):
        row["note"] = f"all {pooled.size} values are tied: the test is undefined"
        return row
    ties = bool(np.unique(pooled).size < pooled.size)
    if not ties and max(x.size, y.size) <= MWU_EXACT_MAX_N:
        method_txt = "method='exact'"
        res = ss.mannwhitneyu(x, y, alternative=alternative, method="exact")
    else:
        method_txt = "method='asymptotic' (normal approximation, tie-corrected), use_continuity=True"
        res = ss.mannwhitneyu(x, y, alternative=alternative, method="asymptotic", use_continuity=True)
    row.update(
        statistic=float(res.statistic),
        p_value=float(res.pvalue),
        effect_size=2.0 * float(res.statistic) / (x.size * y.size) - 1.0,
        method=f"scipy.stats.mannwhitneyu(a, b, {method_txt}, alternative='{alternative}')",
    )
    return row


# ---------------------------------------------------------------------------------------------
# DataFrame-level tests
# ---------------------------------------------------------------------------------------------


def paired_table(
    data: pd.DataFrame, dv: str, within: str, subject: str, a: str, b: str, pair_by: Sequence[str] = ()
) -> pd.DataFrame:
    """Wide table of the pairs: index (subject, *pair_by), columns a and b (values of `within`).

    Only units observed under both levels are kept. A unit observed twice under one level raises
    DataError (the caller must resolve duplicates first).
    """
    keys = [subject, *pair_by]
    _check_columns(data, [dv, within, *keys])
    sub = data.loc[data[within].isin([a, b]), [*keys, within, dv]]
    dup = sub.duplicated([*keys, within], keep=False)
    if dup.any():
        first = sub.loc[dup].iloc[0]
        raise DataError(f"duplicate observations for {dict(first[[*keys, within]])}; one value per unit and level expected")
    wide = sub.pivot(index=keys, columns=within, values=dv)
    for level in (a, b):
        if level not in wide.columns:
            wide[level] = np.nan
    return wide[[a, b]].dropna()


def wilcoxon_test(
    data: pd.DataFrame,
    dv: str,
    within: str,
    subject: str,
    a: str,
    b: str,
    *,
    pair_by: Sequence[str] = (),
    alternative: str = "two-sided",
) -> pd.DataFrame:
    """Wilcoxon signed-rank test of `dv` between levels a and b of `within`, paired by
    (subject, *pair_by): with pair_by=("trial",) each participant x trial is one pair (the paper's
    pooled test). Returns a one-row DataFrame with TEST_COLUMNS."""
    wide = paired_table(data, dv, within, subject, a, b, pair_by)
    n_units = data.loc[data[within].isin([a, b])].groupby([subject, *pair_by]).ngroups if len(data) else 0
    row = wilcoxon_arrays(wide[a].to_numpy(), wide[b].to_numpy(), alternative=alternative, comparison=f"{a} vs {b}")
    dropped = n_units - len(wide)
    if dropped:
        row["note"] = "; ".join(x for x in (row["note"], f"{dropped} unit(s) without both levels dropped") if x)
    return pd.DataFrame([row], columns=TEST_COLUMNS)


def mannwhitney_test(data: pd.DataFrame, dv: str, between: str, a: str, b: str, *, alternative: str = "two-sided") -> pd.DataFrame:
    """Mann-Whitney U test of `dv` between rows where `between` == a and == b (one row per
    independent unit). Returns a one-row DataFrame with TEST_COLUMNS."""
    _check_columns(data, [dv, between])
    x = data.loc[data[between] == a, dv].to_numpy(dtype=float)
    y = data.loc[data[between] == b, dv].to_numpy(dtype=float)
    row = mannwhitney_arrays(x, y, alternative=alternative, comparison=f"{a} vs {b}")
    return pd.DataFrame([row], columns=TEST_COLUMNS)


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm-Bonferroni adjusted p-values (n,) (Holm 1979, step-down): sort the m finite p-values
    ascending, multiply the k-th smallest (k = 0..m-1) by m - k, take the running maximum and cap
    at 1. NaN entries are left out of the family and stay NaN."""
    p = np.asarray(p_values, dtype=float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(~np.isnan(p))
    m = ok.size
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]  # indices of the finite p-values, ascending
    scaled = p[order] * (m - np.arange(m))  # (m,)
    out[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
    return out


def add_holm(tests: pd.DataFrame, family: Sequence[str], p_col: str = "p_value", out_col: str = "p_holm") -> pd.DataFrame:
    """A copy of `tests` with `out_col`: Holm-adjusted `p_col` within each family (rows sharing
    the values of the `family` columns)."""
    _check_columns(tests, [p_col, *family])
    out = tests.copy()
    out[out_col] = np.nan
    col = out.columns.get_loc(out_col)
    positions = out.groupby(list(family), sort=False, dropna=False).indices.values() if family else [np.arange(len(out))]
    for pos in positions:
        out.iloc[pos, col] = holm(out.iloc[pos][p_col].to_numpy(dtype=float))
    return out


# ---------------------------------------------------------------------------------------------
# Descriptives
# ---------------------------------------------------------------------------------------------


def describe(data: pd.DataFrame, dv: str, by: Sequence[str]) -> pd.DataFrame:
    """n, mean, sample SD (ddof=1), median, min and max of `dv` per combination of `by`."""
    _check_columns(data, [dv, *by])
    g = data.groupby(list(by), sort=True, dropna=False)[dv]
    out = g.agg(n="count", mean="mean", sd=lambda s: s.std(ddof=1), median="median", min="min", max="max")
    return out.reset_index()


def percent_reduction(
    data: pd.DataFrame, dv: str, by: Sequence[str], trial: str = "trial", first: int = 1, last: int = 4
) -> pd.DataFrame:
    """Reduction of the mean `dv` from trial `first` to trial `last` per `by` group:
    mean_first, mean_last, reduction (= mean_first - mean_last, units of dv) and
    reduction_pct (= 100 * reduction / mean_first, the paper's "48.0 % reduction")."""
    _check_columns(data, [dv, trial, *by])
    means = data.loc[data[trial].isin([first, last])].groupby([*by, trial], sort=True, dropna=False)[dv].mean()
    wide = means.unstack(trial)
    for t in (first, last):
        if t not in wide.columns:
            wide[t] = np.nan
    out = pd.DataFrame(
        {"mean_first": wide[first], "mean_last": wide[last]}, index=wide.index
    ).reset_index()
    out["reduction"] = out["mean_first"] - out["mean_last"]
    out["reduction_pct"] = 100.0 * out["reduction"] / out["mean_first"]
    out.insert(len(by), "first_trial", first)
    out.insert(len(by) + 1, "last_trial", last)
    return out


def mean_difference(data: pd.DataFrame, dv: str, within: str, a: str, b: str, by: Sequence[str] = ()) -> pd.DataFrame:
    """Mean of `dv` under a and b (all rows, e.g. all four trials) per `by` group, their difference
    diff = mean_a - mean_b (units of dv) and diff_pct = 100 * diff / mean_b (the paper's "ILSA took
    10.2 s (12.97 %) less than teleoperation" is diff = -10.2, diff_pct = -12.97)."""
    _check_columns(data, [dv, within, *by])
    sub = data.loc[data[within].isin([a, b])]
    groups = sub.groupby(list(by), sort=True, dropna=False) if by else [((), sub)]
    rows = []
    for key, g in groups:
        key = key if isinstance(key, tuple) else (key,)
        va = g.loc[g[within] == a, dv].astype(float)
        vb = g.loc[g[within] == b, dv].astype(float)
        mean_a = float(va.mean()) if len(va) else np.nan
        mean_b = float(vb.mean()) if len(vb) else np.nan
        row = dict(zip(by, key))
        row.update(
            comparison=f"{a} vs {b}",
            n_a=int(len(va)),
            n_b=int(len(vb)),
            mean_a=mean_a,
            mean_b=mean_b,
            diff=mean_a - mean_b,
            diff_pct=100.0 * (mean_a - mean_b) / mean_b if mean_b and not np.isnan(mean_b) else np.nan,
        )
        rows.append(row)
    return pd.DataFrame(rows, columns=[*by, "comparison", "n_a", "n_b", "mean_a", "mean_b", "diff", "diff_pct"])


def per_subject_means(data: pd.DataFrame, dv: str, subject: str, by: Sequence[str]) -> pd.DataFrame:
    """Mean of `dv` per subject and `by` combination (e.g. over the four trials), a new long frame."""
    _check_columns(data, [dv, subject, *by])
    return data.groupby([subject, *by], sort=True, dropna=False)[dv].mean().reset_index()


def likert_summary(data: pd.DataFrame, dv: str, by: Sequence[str]) -> pd.DataFrame:
    """n, median, first and third quartile and IQR of `dv` per `by` group (quartiles by linear
    interpolation, numpy's default 'linear' method)."""
    _check_columns(data, [dv, *by])
    g = data.groupby(list(by), sort=True, dropna=False)[dv]
    out = g.agg(
        n="count",
        median="median",
        q1=lambda s: float(np.percentile(s, 25)),
        q3=lambda s: float(np.percentile(s, 75)),
    ).reset_index()
    out["iqr"] = out["q3"] - out["q1"]
    return out
