"""The group-sequential design (analysis/numbers/sequential.py): spending, boundaries and the tests
against known numbers, Holm over the looks by hand, and, by simulation with a known truth
on normal scores (no training), that peeking is paid for: the family-wise error over all
looks stays at alpha, where testing every look at alpha does not; the design has the
power of the fixed 10 seeds with fewer seeds; the equivalence stop is right when the truth
is inside the margin and rare when it is at the margin."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from analysis.numbers import sequential as sq
from analysis.numbers import sequential_sim as sim
from analysis.numbers.stats import mann_whitney_p as rank_p

ALPHA = 0.05
STUDIES = 2500  # Monte Carlo se of a 5% rate: 0.0044


def _bound(p: float) -> float:
    return p + 3 * sim.mc_error(p, STUDIES)


# ---- spending and boundaries ------------------------------------------------------------------


@pytest.mark.parametrize("spending", sq.SPENDING)
def test_spending_reaches_alpha_at_full_information_and_grows(spending):
    values = [sq.spent(t, ALPHA, spending) for t in (0, 0.1, 0.3, 0.5, 0.9, 1.0)]
    assert values[0] == 0 and values[-1] == pytest.approx(ALPHA, rel=1e-12)
    assert all(a < b for a, b in zip(values, values[1:]))


def test_spending_functions_by_their_formulas():
    # O'Brien-Fleming type: 2 - 2 Phi(1.96 / sqrt(t)); Pocock type: alpha log(1 + (e - 1) t).
    assert sq.spent(0.25, ALPHA, "obf") == pytest.approx(2 * stats.norm.sf(1.959964 / 0.5), rel=1e-5)
    assert sq.spent(0.3, ALPHA, "pocock") == pytest.approx(ALPHA * math.log(1 + 0.3 * (math.e - 1)))


def test_one_look_is_the_fixed_test():
    assert sq.boundaries([1.0], ALPHA, "obf", final=True) == [pytest.approx(1.959964, abs=1e-6)]
    assert sq.boundaries([1.0], ALPHA, "pocock", final=True) == [pytest.approx(1.959964, abs=1e-6)]


def test_pocock_type_boundaries_match_the_published_five_look_values():
    # Lan-DeMets Pocock-type spending, 5 equally spaced looks, two-sided 0.05: the values
    # tabulated for it (gsDesign's sfLDPocock gives the same).
    got = sq.boundaries([0.2, 0.4, 0.6, 0.8, 1.0], ALPHA, "pocock", final=True)
    assert got == pytest.approx([2.438, 2.427, 2.410, 2.397, 2.386], abs=2e-3)


@pytest.mark.parametrize("spending", sq.SPENDING)
def test_boundaries_spend_what_the_function_says_by_monte_carlo(spending):
    # An independent check of the numerical integration: Brownian paths at the looks of the
    # default design (3, 5, 7, 9, 10 of 10 seeds) cross each boundary first as often as the
    # spending function allows at that look.
    t = np.array([0.3, 0.5, 0.7, 0.9, 1.0])
    c = np.array(sq.boundaries(t, ALPHA, spending, final=True))
    rng = np.random.default_rng(5)
    paths = np.cumsum(rng.normal(0, np.sqrt(np.diff(t, prepend=0)), (400_000, 5)), axis=1)
    crossed = np.abs(paths / np.sqrt(t)) >= c
    first = np.where(crossed.any(axis=1), crossed.argmax(axis=1), -1)
    cumulative = [np.mean((first >= 0) & (first <= k)) for k in range(5)]
    expected = [sq.spent(x, ALPHA, spending) for x in t[:-1]] + [ALPHA]
    assert cumulative == pytest.approx(expected, abs=1.5e-3)


def test_a_look_that_spends_nothing_cannot_reject():
    assert sq.boundaries([1e-9, 1.0], ALPHA, "obf", final=True)[0] > 30 or math.isinf(
        sq.boundaries([1e-9, 1.0], ALPHA, "obf", final=True)[0])
    assert sq.nominal_level(math.inf) == 0.0


@pytest.mark.parametrize("bad", [[0.5, 0.4], [0.0, 1.0], [0.5, 1.2], []])
def test_boundaries_refuse_fractions_that_do_not_increase_within_0_1(bad):
    with pytest.raises(ValueError, match="information fractions"):
        sq.boundaries(bad, ALPHA)


def test_information_fraction_of_two_groups():
    assert sq.information_fraction(10, 10, 10) == 1.0
    assert sq.information_fraction(5, 5, 10) == pytest.approx(0.5)
    assert sq.information_fraction(3, 5, 10) == pytest.approx(0.2 / (1 / 3 + 1 / 5))
    assert sq.information_fraction(12, 12, 10) == 1.0
    assert sq.information_fraction(0, 5, 10) == 0.0


# ---- the tests -----------------------------------------------------------------------------------


def test_welch_test_is_scipys():
    rng = np.random.default_rng(0)
    for nx, ny in [(3, 3), (4, 7), (10, 10)]:
        x, y = rng.normal(0, 1, nx), rng.normal(1, 3, ny)
        r = sq.welch_test(x, y)
        s = stats.ttest_ind(x, y, equal_var=False)
        ci = s.confidence_interval(0.9)
        assert (r.p, r.statistic, r.df) == pytest.approx((s.pvalue, s.statistic, s.df))
        assert r.interval(0.1) == pytest.approx((ci.low, ci.high))
        assert r.estimate == pytest.approx(x.mean() - y.mean())


def test_welch_test_without_two_runs_or_spread_is_no_test():
    assert math.isnan(sq.welch_test(np.array([1.0]), np.array([1.0, 2.0])).p)
    r = sq.welch_test(np.array([1.0, 1.0]), np.array([2.0, 2.0]))
    assert math.isnan(r.p) and r.interval(0.05) == (-math.inf, math.inf)


@pytest.mark.parametrize(("m", "n"), [(3, 3), (3, 4), (5, 2)])
def test_u_null_distribution_counts_the_orderings(m, n):
    # Every way to place the m arm runs among the m + n ranks, equally likely under the null.
    counts = np.zeros(m * n + 1)
    for ranks in itertools.combinations(range(m + n), m):
        u = sum(r - i for i, r in enumerate(ranks))  # baseline runs below each arm run
        counts[u] += 1
    assert sq.u_null_cdf(m, n) == pytest.approx(tuple(np.cumsum(counts) / counts.sum()))


def test_moses_interval_and_hodges_lehmann_shift_by_hand():
    x, y = np.array([5.0, 7.0, 9.0]), np.array([1.0, 2.0, 3.0])
    r = sq.rank_test(x, y, rank_p)
    # Pairwise differences: 2 3 4 4 5 6 6 7 8 (the shift's median is 5); at level 0.1
    # k = 1 (P(U <= 0) = 0.05): the range of the differences; at 0.4, k = 3 (P(U <= 2) =
    # 0.2): the third smallest and third largest.
    assert r.estimate == 5.0 and r.statistic == 9.0
    assert r.interval(0.1) == (2.0, 8.0)
    assert r.interval(0.4) == (4.0, 6.0)
    assert r.interval(0.05) == (-math.inf, math.inf)  # 3 vs 3 cannot reach 0.05
    assert r.p == pytest.approx(0.1)


def test_rank_test_interval_with_censored_runs_is_unbounded_where_unknown():
    inf = math.inf
    r = sq.rank_test(np.array([inf, inf, 100.0, 110.0]), np.array([inf, 90.0, 95.0, 99.0]),
                     rank_p)
    low, high = r.interval(0.5)
    assert high == inf  # censored arm runs: their gap to the baseline is unbounded above
    r = sq.rank_test(np.array([inf, inf, inf]), np.array([inf, inf, inf]), rank_p)
    assert r.interval(0.5) == (-inf, inf)  # nothing reached the threshold: nothing known
    assert r.estimate == 0.0


def test_rank_test_drops_undefined_values():
    r = sq.rank_test(np.array([0.5, np.nan, 0.7]), np.array([0.1, 0.2, np.nan, 0.3]), rank_p)
    assert (r.n, r.n_baseline) == (2, 3)


# ---- the procedure, by hand ----------------------------------------------------------------------


def _result(p: float, n: int = 10, estimate: float = 1.0, interval=(0.5, 1.5)) -> sq.TestResult:
    return sq.TestResult(n, n, estimate, 3.0, 8.0, p, lambda level: interval)


def _design(**kw) -> sq.Design:
    return sq.Design(**{"margins": {"final_return": 0.2}, **kw})


def _state(m: int = 2, **kw) -> sq.State:
    comps = [sq.Comparison(f"c{i}", f"arm{i}", "final_return", "welch") for i in range(m)]
    return sq.new_state(_design(**kw), comps)


def test_holm_passes_a_decided_comparisons_alpha_to_the_other():
    # One look at full information: each comparison starts at 0.025; c0's p = 0.01 decides
    # it, its 0.025 passes to c1, whose p = 0.04 then clears 0.05 at the same look.
    state = sq.step(_state(), 1, {"c0": (_result(0.01), True), "c1": (_result(0.04), True)})
    assert state.status == {"c0": sq.DECIDED, "c1": sq.DECIDED}
    assert state.history["c0"][-1].alpha == pytest.approx(0.025)
    assert state.history["c1"][-1].alpha == pytest.approx(0.05)
    # Without c0's decision c1 stays at 0.025 and is not decided.
    state = sq.step(_state(), 1, {"c0": (_result(0.3), True), "c1": (_result(0.04), True)})
    assert state.status == {"c0": sq.AT_CAP, "c1": sq.AT_CAP}


def test_equivalence_needs_the_interval_inside_the_margin():
    inside = _result(0.5, estimate=0.0, interval=(-0.1, 0.15))
    astride = _result(0.5, estimate=0.0, interval=(-0.1, 0.25))
    state = sq.step(_state(), 1, {"c0": (inside, False), "c1": (astride, False)})
    assert state.status == {"c0": sq.EQUIVALENT, "c1": sq.OPEN}
    assert sq.next_counts(state, {"baseline": 10, "arm0": 10, "arm1": 10}, "baseline") == {}


def test_an_early_look_of_the_obf_design_needs_a_tiny_p():
    # At 3 of 10 seeds the O'Brien-Fleming boundary at 0.025 asks p < 4.3e-5; p = 1e-3 waits.
    state = sq.step(_state(), 1, {"c0": (_result(1e-3, n=3), False),
                                  "c1": (_result(0.5, n=3), False)})
    look = state.history["c0"][-1]
    assert state.status["c0"] == sq.OPEN
    assert look.level == pytest.approx(4.27e-5, rel=0.01)
    assert look.fraction == pytest.approx(0.3)


def test_next_look_grows_the_open_arms_and_the_baseline_to_the_cap():
    state = _state()
    seeds = {"baseline": 3, "arm0": 3, "arm1": 3}
    assert sq.next_counts(state, seeds, "baseline") == {"arm0": 5, "arm1": 5, "baseline": 5}
    state.status["c0"] = sq.DECIDED
    assert sq.next_counts(state, {"baseline": 9, "arm0": 5, "arm1": 9}, "baseline") == {
        "arm1": 10, "baseline": 10}
    assert sq.is_final(state.design, 10, 10) and not sq.is_final(state.design, 10, 9)


def test_design_refuses_bad_values():
    for kw, word in [({"alpha": 1.5}, "alpha"), ({"spending": "linear"}, "spending"),
                     ({"max_seeds": 1}, "max_seeds"), ({"margins": {"auc": -1}}, "margin")]:
        with pytest.raises(ValueError, match=word):
            sq.Design(**kw)
    d = sq.Design(spending="pocock", margins={"auc": 10.0})
    assert sq.Design.from_dict(d.to_dict()) == d


# ---- by simulation, with a known truth --------------------------------------------------------


@pytest.mark.parametrize("m", [1, 2])
def test_family_wise_error_over_all_looks_stays_at_alpha_under_the_null(m):
    o = sim.simulate(sq.Design(), "normal", [0.0] * m, STUDIES, seed=11 + m, contrast=m == 1)
    assert o.any_decided <= _bound(ALPHA), o
    if m == 1:
        # The same draws tested at alpha at every look, with nothing spent: the error the
        # design pays for (about 0.11), which the same check rejects.
        assert o.naive_any > _bound(ALPHA), o


def test_power_against_a_real_effect_with_fewer_seeds_than_fixed_10():
    o = sim.simulate(sq.Design(), "normal", [2.0], 1000, seed=21)
    assert o.right >= 0.95 and o.wrong == 0
    assert o.seeds_per_arm < 7.5  # against 10 for the fixed design, which it matches in power
    assert o.right >= o.fixed_right - 0.03


def test_equivalence_stop_is_right_when_the_truth_is_inside_the_margin():
    o = sim.simulate(sq.Design(), "normal", [0.0], 1000, seed=31, margin_sd=1.5, contrast=False)
    assert o.equivalent >= 0.6, o


def test_equivalence_is_rarely_claimed_when_the_truth_is_at_the_margin():
    # The truth is 1.5 sd, the margin 1.5 sd: claiming "within the margin" is an error,
    # made at most alpha / 2 of the time (one side of the simultaneous interval).
    o = sim.simulate(sq.Design(), "normal", [1.5], STUDIES, seed=41, margin_sd=1.5, contrast=False)
    assert o.equivalent <= _bound(ALPHA / 2), o
