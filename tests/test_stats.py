import numpy as np
import pytest

from polaris_cli.stats import Rate, fit_logistic, mcnemar_exact, wilson


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [  # Newcombe (1998) Stat. Med. 17:857, Table II, method 3 (Wilson score, no cc)
        (81, 263, 0.2553, 0.3662),
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0, 0.1611),
        (1, 29, 0.0061, 0.1718),
    ],
)
def test_wilson_matches_known_values(k: int, n: int, lo: float, hi: float) -> None:
    got = wilson(k, n)
    assert got[0] == pytest.approx(lo, abs=5e-4)
    assert got[1] == pytest.approx(hi, abs=5e-4)


def test_wilson_rejects_impossible_counts() -> None:
    with pytest.raises(ValueError):
        wilson(11, 10)


def test_rate_text_and_dict() -> None:
    r = Rate(27, 30)
    assert r.text().startswith("90.0% [")
    assert r.to_dict()["n"] == 30


def test_logistic_recovers_known_curve() -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 10, 4000)
    true_p = 1 / (1 + np.exp(-(6.0 - 1.2 * x)))  # J50 = 5, J90 = (ln 9 - 6)/-1.2
    y = rng.random(x.size) < true_p
    fit = fit_logistic(x, y)
    assert fit.impulse_at(0.5) == pytest.approx(5.0, abs=0.15)
    assert fit.impulse_at(0.9) == pytest.approx((np.log(9) - 6.0) / -1.2, abs=0.2)


def test_logistic_separated_data_stays_finite() -> None:
    x = np.arange(10.0)
    y = x < 4.5
    fit = fit_logistic(x, y)
    assert np.isfinite(fit.a) and np.isfinite(fit.b) and fit.b < 0
    assert 3.5 < fit.impulse_at(0.5) < 5.5


@pytest.mark.parametrize(
    ("b", "c", "p"),
    [  # two-sided binomial tails by hand: 2 * sum_{i<=k} C(n, i) / 2^n
        (0, 0, 1.0),
        (0, 6, 2 / 64),
        (1, 5, 2 * 7 / 64),
        (5, 1, 2 * 7 / 64),
        (3, 3, 1.0),
        (0, 5, 2 / 32),  # the smallest n where all-one-way is significant at 5%
        (0, 4, 2 / 16),  # ... and the largest where it is not
    ],
)
def test_mcnemar_exact_by_hand(b: int, c: int, p: float) -> None:
    assert mcnemar_exact(b, c) == pytest.approx(p)


def test_mcnemar_large_counts_do_not_overflow() -> None:
    assert mcnemar_exact(600, 600) == pytest.approx(1.0)
    assert 0.0 <= mcnemar_exact(500, 700) < 1e-7
