"""Statistics on small hand-made data, checked against hand computation and against scipy /
pingouin called directly with explicit methods (independent of `analysis.stats`)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pingouin
import pytest
import scipy.stats as ss

from analysis import stats
from ilsa.exceptions import DataError


# --- Wilcoxon signed-rank ----------------------------------------------------------------------


def test_wilcoxon_all_positive_five_pairs_gives_w_zero_and_exact_p_two_over_32():
    # d = 1..5 all positive: R+ = 15, R- = 0, W = 0; exact two-sided p = 2 * (1/2**5) = 0.0625.
    row = stats.wilcoxon_arrays(np.array([2.0, 4, 6, 8, 10]), np.array([1.0, 2, 3, 4, 5]))
    assert row["statistic"] == 0.0
    assert row["p_value"] == pytest.approx(2 / 32, abs=1e-12)
    assert row["effect_size"] == 1.0
    assert row["n"] == 5
    assert "smallest attainable p with n=5 is 0.0625" in row["note"]
    assert "method='exact'" in row["method"] and "zero_method='wilcox'" in row["method"]


def test_wilcoxon_with_tied_ranks_notes_its_smallest_attainable_p_too():
    # d = 1, 1, 2, 3 (tied ranks 1.5, 1.5, 3, 4): all 16 sign assignments; the all-positive one
    # (R+ = 10) and its mirror are the most extreme, so the smallest two-sided p is 2/16.
    row = stats.wilcoxon_arrays(np.array([1.0, 1, 2, 3]), np.zeros(4))
    assert "ties present" in row["method"]
    assert row["p_value"] == pytest.approx(2 / 16, abs=1e-12)
    assert "smallest attainable p with n=4 (tied ranks) is 0.125 > 0.05" in row["note"]
    many = stats.wilcoxon_arrays(np.array([1.0, 1, 2, 3, 4, 5, 6, 7]), np.zeros(8))  # 2/256 < 0.05: no note
    assert "smallest attainable" not in many["note"]


def test_wilcoxon_sees_ties_that_float_noise_in_summed_times_would_hide():
    # times summed from 0.05 s steps carry ~1e-11 s noise: 10.0 s and -10.0 s differences must tie
    clean_a = np.array([50.15, 60.0, 45.5, 70.25, 33.0])
    b = clean_a - np.array([10.0, -10.0, 3.0, 4.5, 2.0])
    noisy_a = clean_a + np.array([1.5e-11, -9.6e-12, 0.0, 2e-12, 0.0])
    clean, noisy = stats.wilcoxon_arrays(clean_a, b), stats.wilcoxon_arrays(noisy_a, b)
    assert "ties present" in clean["method"] and noisy["method"] == clean["method"]
    assert (noisy["statistic"], noisy["p_value"]) == (clean["statistic"], clean["p_value"])


def test_wilcoxon_mixed_signs_matches_hand_counted_exact_distribution():
    # d = -1, 2, 3, -4, 5, 6 -> ranks 1..6; R+ = 16, R- = 5, W = 5.
    # Subsets of {1..6} with sum <= 5: {}, 1, 2, 3, 4, 5, 12, 13, 14, 23 -> 10 of 64; p = 20/64.
    b = np.zeros(6)
    a = np.array([-1.0, 2, 3, -4, 5, 6])
    row = stats.wilcoxon_arrays(a, b)
    assert row["statistic"] == 5.0
    assert row["p_value"] == pytest.approx(20 / 64, abs=1e-12)
    assert row["effect_size"] == pytest.approx((16 - 5) / 21)
    oracle = ss.wilcoxon(a, b, method="exact", zero_method="wilcox", correction=False)
    assert row["p_value"] == pytest.approx(oracle.pvalue, abs=1e-12)


def test_wilcoxon_with_ties_and_zero_uses_exact_conditional_enumeration():
    # d = 0, 1, -1, 2, 2, 3: zero dropped; |d| ranks 1.5, 1.5, 3.5, 3.5, 5 -> R+ = 13.5, R- = 1.5.
    # Sign patterns (32) with R- <= 1.5: none, either 1.5 -> 3; two-sided p = 2 * 3/32 = 0.1875.
    a = np.array([5.0, 6, 4, 7, 7, 8])
    b = np.array([5.0, 5, 5, 5, 5, 5])
    row = stats.wilcoxon_arrays(a, b)
    assert row["statistic"] == 1.5
    assert row["p_value"] == pytest.approx(6 / 32, abs=1e-12)
    assert row["effect_size"] == pytest.approx(12 / 15)
    assert "1 zero difference(s) dropped" in row["note"]
    oracle = ss.wilcoxon(a, b, zero_method="wilcox", method=ss.PermutationMethod(n_resamples=9999))
    assert row["p_value"] == pytest.approx(oracle.pvalue, abs=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_exact_conditional_p_equals_scipy_permutation_test_on_tied_likert_data(seed):
    rng = np.random.default_rng(seed)
    a = rng.integers(1, 8, 10).astype(float)
    b = rng.integers(1, 8, 10).astype(float)
    if np.all(a == b):
        pytest.skip("degenerate draw")
    oracle = ss.wilcoxon(a, b, zero_method="wilcox", method=ss.PermutationMethod(n_resamples=9999))
    assert stats.signed_rank_exact_conditional_p(a - b) == pytest.approx(oracle.pvalue, abs=1e-12)


def test_wilcoxon_large_tied_sample_uses_scipy_asymptotic_without_continuity_correction():
    rng = np.random.default_rng(3)
    a = np.round(rng.normal(0, 2, 30))
    b = np.round(rng.normal(1, 2, 30))
    row = stats.wilcoxon_arrays(a, b)
    oracle = ss.wilcoxon(a, b, zero_method="wilcox", correction=False, method="asymptotic")
    assert row["p_value"] == pytest.approx(oracle.pvalue, rel=1e-12)
    assert row["statistic"] == pytest.approx(oracle.statistic)
    assert "method='asymptotic'" in row["method"]


def test_wilcoxon_rank_biserial_matches_pingouin_rbc():
    rng = np.random.default_rng(7)
    a = rng.normal(10, 3, 12)
    b = rng.normal(11, 3, 12)
    row = stats.wilcoxon_arrays(a, b)
    pg = pingouin.wilcoxon(a, b)
    assert row["effect_size"] == pytest.approx(float(pg["RBC"].iloc[0]), abs=1e-12)
    assert row["statistic"] == pytest.approx(float(pg["W_val"].iloc[0]))


def test_wilcoxon_with_all_differences_zero_gives_nan_and_reason():
    row = stats.wilcoxon_arrays(np.array([3.0, 4, 5]), np.array([3.0, 4, 5]))
    assert math.isnan(row["p_value"]) and math.isnan(row["statistic"])
    assert row["note"] == "all 3 differences are zero: the test is undefined"


def test_wilcoxon_with_one_nonzero_difference_gives_nan_and_reason():
    row = stats.wilcoxon_arrays(np.array([3.0, 4, 6]), np.array([3.0, 4, 5]))
    assert math.isnan(row["p_value"])
    assert "only 1 non-zero difference(s); need >= 2" in row["note"]


def test_wilcoxon_with_no_pairs_gives_nan_and_reason():
    row = stats.wilcoxon_arrays(np.array([]), np.array([]))
    assert math.isnan(row["p_value"]) and row["note"] == "no complete pairs" and row["n"] == 0


# --- Mann-Whitney U ----------------------------------------------------------------------------


def test_mannwhitney_complete_separation_gives_u_zero_and_exact_p_two_over_35():
    # U_x = 0; exact two-sided p = 2 / C(7, 3) = 2/35; rank-biserial = -1.
    row = stats.mannwhitney_arrays(np.array([1.0, 2, 3]), np.array([4.0, 5, 6, 7]))
    assert row["statistic"] == 0.0
    assert row["p_value"] == pytest.approx(2 / 35, abs=1e-12)
    assert row["effect_size"] == -1.0
    assert row["n_a"] == 3 and row["n_b"] == 4 and row["n"] == 7


def test_mannwhitney_u_is_hand_counted_and_p_matches_scipy_exact():
    x = np.array([1.0, 4, 6])
    y = np.array([2.0, 3, 5, 7])
    # pairs with x > y: 4>2, 4>3, 6>2, 6>3, 6>5 -> U_x = 5; r = 2*5/12 - 1.
    row = stats.mannwhitney_arrays(x, y)
    assert row["statistic"] == 5.0
    assert row["effect_size"] == pytest.approx(2 * 5 / 12 - 1)
    assert row["p_value"] == pytest.approx(ss.mannwhitneyu(x, y, method="exact").pvalue, abs=1e-12)
    assert "method='exact'" in row["method"]


def test_mannwhitney_with_ties_uses_asymptotic_with_continuity_and_matches_scipy():
    x = np.array([1.0, 2, 2, 3, 5, 5])
    y = np.array([2.0, 4, 5, 6, 6, 7])
    row = stats.mannwhitney_arrays(x, y)
    oracle = ss.mannwhitneyu(x, y, method="asymptotic", use_continuity=True)
    assert row["p_value"] == pytest.approx(oracle.pvalue, rel=1e-12)
    assert "use_continuity=True" in row["method"]


def test_mannwhitney_rank_biserial_matches_pingouin():
    x = np.array([1.0, 2, 3, 4, 5, 6.5])
    y = np.array([2.0, 1.5, 5.5, 7, 9, 4.5])
    row = stats.mannwhitney_arrays(x, y)
    pg = pingouin.mwu(x, y)
    assert row["effect_size"] == pytest.approx(float(pg["RBC"].iloc[0]), abs=1e-12)


def test_mannwhitney_effect_size_equals_the_pairwise_dominance_count_with_ties():
    x = np.array([1.0, 2, 2, 3, 5, 5])
    y = np.array([2.0, 4, 5, 6, 6, 7])
    # pairwise: x > y minus x < y over the 36 pairs, counted directly (ties count for neither)
    assert stats.mannwhitney_arrays(x, y)["effect_size"] == pytest.approx(stats.rank_biserial_independent(x, y))
    gt = sum(xi > yi for xi in x for yi in y)
    lt = sum(xi < yi for xi in x for yi in y)
    assert stats.rank_biserial_independent(x, y) == pytest.approx((gt - lt) / 36)


def test_paired_rank_biserial_function_matches_the_test_row_and_pingouin():
    a = np.array([5.0, 6, 4, 7, 7, 8, 3])
    b = np.array([5.0, 5, 5, 5, 5, 5, 5])
    assert stats.rank_biserial_paired(a - b) == pytest.approx(stats.wilcoxon_arrays(a, b)["effect_size"])
    assert stats.rank_biserial_paired(a - b) == pytest.approx(float(pingouin.wilcoxon(a, b)["RBC"].iloc[0]))
    assert math.isnan(stats.rank_biserial_paired(np.zeros(3)))


def test_mannwhitney_all_values_tied_or_too_few_gives_nan_with_reason():
    tied = stats.mannwhitney_arrays(np.array([2.0, 2, 2]), np.array([2.0, 2]))
    assert math.isnan(tied["p_value"]) and tied["note"] == "all 5 values are tied: the test is undefined"
    few = stats.mannwhitney_arrays(np.array([1.0]), np.array([2.0, 3]))
    assert math.isnan(few["p_value"]) and "too few observations (n_a=1, n_b=2)" in few["note"]


# --- Holm, descriptives ------------------------------------------------------------------------


def test_holm_adjustment_matches_hand_computation_and_skips_nan():
    # sorted 0.01, 0.03, 0.04 -> 3*0.01 = 0.03, 2*0.03 = 0.06, max(0.06, 1*0.04) = 0.06.
    out = stats.holm([0.01, 0.04, float("nan"), 0.03])
    assert out[0] == pytest.approx(0.03) and out[1] == pytest.approx(0.06) and out[3] == pytest.approx(0.06)
    assert math.isnan(out[2])


@pytest.mark.parametrize("seed", range(5))
def test_holm_equals_pingouin_multicomp(seed):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 0.2, 7)
    p[rng.integers(0, 7)] = np.nan
    _, oracle = pingouin.multicomp(p.copy(), method="holm")
    np.testing.assert_allclose(stats.holm(p), oracle, rtol=1e-12, equal_nan=True)


def test_holm_of_tied_p_values_and_capping_at_one():
    assert list(stats.holm([0.5, 0.5, 0.01])) == pytest.approx([1.0, 1.0, 0.03])


def test_add_holm_adjusts_within_each_family_only():
    t = pd.DataFrame({"fam": ["a", "a", "b"], "p_value": [0.02, 0.04, 0.02]})
    out = stats.add_holm(t, ["fam"])
    assert list(out["p_holm"]) == pytest.approx([0.04, 0.04, 0.02])
    assert "p_holm" not in t.columns


def test_describe_and_percent_reduction_match_hand_values():
    df = pd.DataFrame({"cond": ["x"] * 4, "trial": [1, 1, 4, 4], "t": [90.0, 94.0, 46.0, 50.0]})
    d = stats.describe(df, "t", ["cond", "trial"])
    assert list(d["mean"]) == [92.0, 48.0]
    assert d["sd"].iloc[0] == pytest.approx(math.sqrt(8.0))  # ((2^2 + 2^2) / 1)
    r = stats.percent_reduction(df, "t", ["cond"])
    assert r["reduction"].iloc[0] == 44.0
    assert r["reduction_pct"].iloc[0] == pytest.approx(100 * 44 / 92)


def test_mean_difference_reproduces_the_papers_arithmetic():
    # paper §IV-C-1: ILSA 10.2 s (12.97 %) faster than teleop -> teleop mean 78.64, ILSA 68.44.
    df = pd.DataFrame({"c": ["ilsa", "ilsa", "teleop", "teleop"], "t": [68.0, 68.88, 78.0, 79.28]})
    out = stats.mean_difference(df, "t", "c", "ilsa", "teleop")
    assert out["diff"].iloc[0] == pytest.approx(-10.2)
    assert out["diff_pct"].iloc[0] == pytest.approx(-100 * 10.2 / 78.64)


def test_likert_summary_gives_median_and_linear_iqr():
    df = pd.DataFrame({"item": ["q"] * 5, "r": [1, 2, 4, 6, 7]})
    out = stats.likert_summary(df, "r", ["item"])
    assert out["median"].iloc[0] == 4 and out["q1"].iloc[0] == 2 and out["q3"].iloc[0] == 6 and out["iqr"].iloc[0] == 4


# --- DataFrame-level tests ---------------------------------------------------------------------


def _long_times() -> pd.DataFrame:
    rows = []
    times = {  # participant -> (ilsa trials 1-4, teleop trials 1-4)
        "p1": ([90, 70, 60, 50], [95, 92, 90, 91]),
        "p2": ([86, 80, 62, 55], [80, 88, 86, 84]),
        "p3": ([99, 75, 58, 49], [97, 90, 94, 93]),
    }
    for p, (il, te) in times.items():
        for k in range(4):
            rows.append({"participant": p, "condition": "ilsa", "trial": k + 1, "t": float(il[k])})
            rows.append({"participant": p, "condition": "teleop", "trial": k + 1, "t": float(te[k])})
    return pd.DataFrame(rows)


def test_pooled_wilcoxon_pairs_participant_by_trial():
    df = _long_times()
    res = stats.wilcoxon_test(df, "t", "condition", "participant", "ilsa", "teleop", pair_by=("trial",))
    assert res["n"].iloc[0] == 12
    wide = df.pivot_table(index=["participant", "trial"], columns="condition", values="t")
    oracle = ss.wilcoxon(wide["ilsa"], wide["teleop"], method="exact", zero_method="wilcox", correction=False)
    assert res["p_value"].iloc[0] == pytest.approx(oracle.pvalue, abs=1e-12)
    assert res["statistic"].iloc[0] == pytest.approx(oracle.statistic)


def test_per_participant_mean_wilcoxon_uses_one_pair_per_participant():
    df = _long_times()
    means = stats.per_subject_means(df, "t", "participant", ["condition"])
    res = stats.wilcoxon_test(means, "t", "condition", "participant", "ilsa", "teleop")
    assert res["n"].iloc[0] == 3
    # ILSA means 67.5, 70.75, 70.25 vs teleop 92, 84.5, 93.5: all negative -> W = 0, p = 2/8.
    assert res["statistic"].iloc[0] == 0.0 and res["p_value"].iloc[0] == pytest.approx(0.25)


def test_unpaired_units_are_dropped_and_counted_in_the_note():
    df = _long_times()
    df = df.loc[~((df["participant"] == "p3") & (df["condition"] == "teleop") & (df["trial"] == 4))]
    res = stats.wilcoxon_test(df, "t", "condition", "participant", "ilsa", "teleop", pair_by=("trial",))
    assert res["n"].iloc[0] == 11
    assert "1 unit(s) without both levels dropped" in res["note"].iloc[0]


def test_duplicate_observation_raises_data_error_naming_the_unit():
    df = _long_times()
    df = pd.concat([df, df.iloc[[0]]])
    with pytest.raises(DataError, match="duplicate observations for .*'participant': 'p1'"):
        stats.wilcoxon_test(df, "t", "condition", "participant", "ilsa", "teleop", pair_by=("trial",))


def test_missing_column_raises_data_error_listing_available_columns():
    with pytest.raises(DataError, match="missing column\\(s\\) score; available: participant, condition, trial, t"):
        stats.describe(_long_times(), "score", ["condition"])


def test_statistics_functions_never_modify_their_input():
    df = _long_times()
    before = df.copy()
    stats.wilcoxon_test(df, "t", "condition", "participant", "ilsa", "teleop", pair_by=("trial",))
    stats.mannwhitney_test(df, "t", "condition", "ilsa", "teleop")
    stats.describe(df, "t", ["condition", "trial"])
    stats.percent_reduction(df, "t", ["condition"])
    stats.mean_difference(df, "t", "condition", "ilsa", "teleop")
    stats.per_subject_means(df, "t", "participant", ["condition"])
    stats.likert_summary(df, "t", ["condition"])
    pd.testing.assert_frame_equal(df, before)


def test_every_test_row_records_library_versions():
    row = stats.wilcoxon_arrays(np.array([1.0, 2, 3]), np.array([0.0, 0, 0]))
    assert f"scipy={ss.__name__ and __import__('scipy').__version__}" in row["library_versions"]
    assert f"numpy={np.__version__}" in row["library_versions"] and "pandas=" in row["library_versions"]
