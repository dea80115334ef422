"""Algorithm 1's selection, against the formula written out independently, and its properties."""

import math
from decimal import Decimal

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from mapper_pbt.population.selection import SelectionError, fitness_values, select

returns_lists = st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=1, max_size=12)


def paper_formula(returns, eta):
    """p_i = 1 - exp(eta R_bar_i) / exp(eta R_bar_j), R_bar = R / (R_max - R_min), written as in the paper
    (no shortcuts), with the stated R_max == R_min rule. The exponentials in decimal arithmetic (28 digits, an
    exponent range no return reaches): in floats exp(eta R_bar) underflows to 0 for returns far from 0 against
    their spread (hypothesis found [-6809, -6843] at eta 6: 0 / 0)."""
    spread = max(returns) - min(returns)
    if spread == 0:
        return [0.0] * len(returns), [0.0] * len(returns)
    normalized = [r / spread for r in returns]
    best = max(normalized)
    exp = [(Decimal(eta) * Decimal(n)).exp() for n in normalized]
    top = (Decimal(eta) * Decimal(best)).exp()
    return normalized, [float(1 - e / top) for e in exp]


def test_matches_the_paper_formula_on_a_hand_example():
    returns = [10.0, 4.0, 7.0, -2.0]
    result = select(returns, eta=2.0, rng=np.random.default_rng(0))
    normalized, p = paper_formula(returns, 2.0)
    assert [r.member_id for r in result.records] == [0, 1, 2, 3]
    assert result.best_member_id == 0
    np.testing.assert_allclose([r.normalized_return for r in result.records], normalized)
    np.testing.assert_allclose([r.p_replace for r in result.records], p, atol=1e-12)
    # by hand: spread 12; p_3 = 1 - exp(2 * (-12 / 12)) = 1 - e^-2
    assert result.records[3].p_replace == pytest.approx(1 - math.exp(-2))
    assert result.records[1].p_replace == pytest.approx(1 - math.exp(-1))


@settings(max_examples=200, deadline=None)
@given(returns=returns_lists, eta=st.floats(0.0, 10.0), seed=st.integers(0, 2**32 - 1))
@example(returns=[-6809.0, -6843.0], eta=6.0, seed=0)  # the float oracle's 0 / 0 (paper_formula)
@example(returns=[-6808.0, -6863.0], eta=6.0, seed=0)  # its 1 - 0 against the product's 0.9975
def test_matches_the_formula_and_the_draws(returns, eta, seed):
    result = select(returns, eta, np.random.default_rng(seed))
    normalized, p = paper_formula(returns, eta)
    draws = np.random.default_rng(seed).random(len(returns))
    best = int(np.argmax(returns))
    np.testing.assert_allclose([r.normalized_return for r in result.records], normalized, rtol=1e-12)
    np.testing.assert_allclose([r.p_replace for r in result.records], p, atol=1e-9)
    np.testing.assert_array_equal([r.draw for r in result.records], draws)
    for record, draw, p_i in zip(result.records, draws, [r.p_replace for r in result.records], strict=True):
        assert record.replaced == (draw < p_i)
        assert record.best_member_id == best
        assert record.source_member_id == (best if record.replaced else record.member_id)
    assert not result.records[best].replaced and result.records[best].p_replace == 0.0
    assert all(0.0 <= r.p_replace < 1.0 for r in result.records)


@settings(max_examples=100, deadline=None)
@given(returns=returns_lists, eta=st.floats(0.0, 10.0))
def test_probability_is_monotone_decreasing_in_the_return(returns, eta):
    """The paper's prose says p_i is the chance to *keep*; Algorithm 1 replaces with p_i. The lower the
    return, the likelier the replacement, which is only true of the algorithm's reading."""
    result = select(returns, eta, np.random.default_rng(0))
    pairs = sorted((r.accumulated_return, r.p_replace) for r in result.records)
    for (r_low, p_low), (r_high, p_high) in zip(pairs, pairs[1:], strict=False):
        assert r_low <= r_high and p_low >= p_high


def test_lower_return_is_replaced_more_often_empirically():
    """Prose-vs-algorithm: over many generations the worst member is replaced most, the best never, and
    each member's frequency matches p_i within 4 standard errors."""
    returns = [0.0, 5.0, 9.0, 10.0]
    rng = np.random.default_rng(42)
    trials = 20_000
    counts = np.zeros(4)
    for _ in range(trials):
        counts += [r.replaced for r in select(returns, 2.0, rng).records]
    frequencies = counts / trials
    p = np.array(paper_formula(returns, 2.0)[1])
    assert np.all(np.abs(frequencies - p) <= 4 * np.sqrt(p * (1 - p) / trials) + 1e-12)
    assert frequencies[0] > frequencies[1] > frequencies[2] > frequencies[3] == 0.0


def test_equal_returns_replace_nobody_and_still_draw_for_everyone():
    rng, twin = np.random.default_rng(5), np.random.default_rng(5)
    result = select([3.0, 3.0, 3.0], 2.0, rng)
    assert all(r.p_replace == 0.0 and r.normalized_return == 0.0 and not r.replaced for r in result.records)
    assert result.best_member_id == 0 and result.replacements == {}
    twin.random(3)
    assert rng.random() == twin.random()


def test_single_member_is_never_replaced():
    result = select([-7.5], 2.0, np.random.default_rng(0))
    assert result.records[0].p_replace == 0.0 and not result.records[0].replaced


def test_ties_for_the_best_go_to_the_lowest_member_id():
    result = select({4: 1.0, 2: 9.0, 7: 9.0, 0: -3.0}, 2.0, np.random.default_rng(0))
    assert result.best_member_id == 2
    assert [r.member_id for r in result.records] == [0, 2, 4, 7]
    assert {r.member_id: r.p_replace for r in result.records}[7] == 0.0


def test_a_mapping_with_missing_members_keeps_the_ids():
    returns = {0: 1.0, 3: 10.0, 5: -2.0}
    result = select(returns, 2.0, np.random.default_rng(1))
    draws = np.random.default_rng(1).random(3)
    assert [r.member_id for r in result.records] == [0, 3, 5]
    assert result.best_member_id == 3
    np.testing.assert_array_equal([r.draw for r in result.records], draws)
    for record in result.records:
        if record.replaced:
            assert result.replacements[record.member_id] == 3


def test_draws_do_not_depend_on_the_outcome():
    """The same generator state gives the same draws whatever the returns, and leaves the generator in
    the same state, so later random decisions of the run do not shift with selection outcomes."""
    first, second = np.random.default_rng(9), np.random.default_rng(9)
    a = select([1.0, 2.0, 3.0], 2.0, first)
    b = select([3.0, 3.0, 3.0], 0.0, second)
    assert [r.draw for r in a.records] == [r.draw for r in b.records]
    assert first.bit_generator.state == second.bit_generator.state


def test_eta_scales_the_pressure():
    returns = [0.0, 1.0]
    p = [select(returns, eta, np.random.default_rng(0)).records[0].p_replace for eta in (0.0, 1.0, 2.0, 8.0)]
    assert p[0] == 0.0 and p[0] < p[1] < p[2] < p[3] < 1.0
    assert p[2] == pytest.approx(1 - math.exp(-2))


def test_precision_with_large_returns_and_a_small_spread():
    # R_bar_i - R_bar_j computed naively cancels digits here; the result must still be exact to 1e-9.
    returns = [1e9, 1e9 + 1.0]
    result = select(returns, 2.0, np.random.default_rng(0))
    assert result.records[0].p_replace == pytest.approx(1 - math.exp(-2), abs=1e-9)


def test_rows_carry_the_results_table_columns():
    rows = select([1.0, 2.0], 2.0, np.random.default_rng(0)).to_rows()
    assert set(rows[0]) == {"member_id", "accumulated_return", "normalized_return", "p_replace", "draw",
                            "replaced", "source_member_id", "best_member_id", "fitness", "fitness_kind"}
    assert rows[1]["fitness"] == 2.0 and rows[1]["fitness_kind"] == "return"


@pytest.mark.parametrize("returns, eta, message", [
    ([], 2.0, "empty"),
    ([1.0, float("nan")], 2.0, "accumulated_returns\\[1\\]"),
    ({3: float("inf")}, 2.0, "accumulated_returns\\[3\\]"),
    ([1.0, 2.0], -1.0, "eta"),
    ([1e308, -1e308], 2.0, "overflows"),
])
def test_bad_inputs_are_named(returns, eta, message):
    with pytest.raises(SelectionError, match=message):
        select(returns, eta, np.random.default_rng(0))


# ------------------------------------------------------------------ evolution.fitness
def test_success_fitness_ranks_a_return_gamer_last():
    """The reward hack the issue names: member 0 avoids collisions and never arrives (highest return, no
    success); ranked by return it spreads, ranked by success it is the one replaced."""
    returns = {0: 50.0, 1: 10.0, 2: 20.0}
    success = {0: 0.0, 1: 0.9, 2: 0.6}
    by_return = select(returns, 2.0, np.random.default_rng(0))
    assert by_return.best_member_id == 0
    ranked = fitness_values("success", returns, success)
    by_success = select(returns, 2.0, np.random.default_rng(0), fitness=ranked, fitness_kind="success")
    assert by_success.best_member_id == 1
    # the formula on the ranked values: spread 0.9, p_0 = 1 - exp(2 (0 - 0.9) / 0.9) = 1 - e^-2
    assert by_success.records[0].p_replace == pytest.approx(1 - math.exp(-2))
    assert [r.accumulated_return for r in by_success.records] == [50.0, 10.0, 20.0]  # the returns stay
    assert [r.fitness for r in by_success.records] == [0.0, 0.9, 0.6]
    assert {row["fitness_kind"] for row in by_success.to_rows()} == {"success"}


def test_success_return_breaks_ties_by_the_return_at_full_strength():
    returns = {0: 5.0, 1: 9.0, 2: 1.0}
    ranked = fitness_values("success_return", returns, {0: 1.0, 1: 1.0, 2: 1.0})
    result = select(returns, 2.0, np.random.default_rng(3), fitness=ranked, fitness_kind="success_return")
    plain = select(returns, 2.0, np.random.default_rng(3))
    # equal success: the ranking and the probabilities are those of the returns alone
    assert result.best_member_id == plain.best_member_id == 1
    np.testing.assert_allclose([r.p_replace for r in result.records], [r.p_replace for r in plain.records],
                               rtol=1e-6)


@example(returns=[0.0, 5e-324], successes=[0] * 8)  # a subnormal spread: the tie-break once underflowed
@settings(max_examples=200, deadline=None)
@given(returns=st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=2, max_size=8),
       successes=st.lists(st.integers(0, 40), min_size=8, max_size=8))
def test_success_return_orders_by_success_first(returns, successes):
    """Lexicographic: a member of higher success always ranks above one of lower success, whatever the
    returns; among equal successes the higher return ranks higher (returns closer than 1e-6 of their spread
    may tie: the tie-break's resolution)."""
    ids = range(len(returns))
    success = {i: successes[i] / 40 for i in ids}
    ranked = fitness_values("success_return", dict(enumerate(returns)), success)
    for a in ids:
        for b in ids:
            if success[a] > success[b]:
                assert ranked[a] > ranked[b]
            elif success[a] == success[b] and returns[a] - returns[b] > 1e-6 * (max(returns) - min(returns)):
                assert ranked[a] > ranked[b]


def test_fitness_bad_inputs_are_named():
    with pytest.raises(SelectionError, match="evolution.fitness = 'speed'"):
        fitness_values("speed", {0: 1.0}, {0: 1.0})
    with pytest.raises(SelectionError, match=r"no value for member\(s\) \[1\]"):
        fitness_values("success", {0: 1.0, 1: 2.0}, {0: 1.0})
    with pytest.raises(SelectionError, match=r"mean_successes\[0\] = nan"):
        fitness_values("success", {0: 1.0}, {0: float("nan")})
    with pytest.raises(SelectionError, match="fitness: members"):
        select({0: 1.0, 1: 2.0}, 2.0, np.random.default_rng(0), fitness={0: 1.0})
    with pytest.raises(SelectionError, match=r"discounted_returns: no value for member\(s\) \[1\]"):
        fitness_values("discounted_return", {0: 1.0, 1: 2.0}, {}, {0: 0.5})
    with pytest.raises(SelectionError, match=r"discounted_returns\[0\] = nan"):
        fitness_values("discounted_return", {0: 1.0}, {}, {0: float("nan")})
    assert fitness_values("discounted_return", {0: 1.0, 1: 2.0}, {}, {0: 0.5, 1: -0.5, 2: 9.0}) == {0: 0.5, 1: -0.5}
