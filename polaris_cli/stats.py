"""Honest statistics for push trials: Wilson intervals and survival-curve fits."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (95% by default).

    Why Wilson: unlike the normal approximation it stays inside [0, 1] and keeps its
    coverage at 0/n and n/n, which is where good strategies sit.
    """
    if n <= 0:
        return (0.0, 1.0)
    if not 0 <= k <= n:
        raise ValueError(f"k={k} must lie in [0, n={n}]")
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class Rate:
    """k of n, with its 95% Wilson interval."""

    k: int
    n: int

    @property
    def p(self) -> float:
        return self.k / self.n if self.n else float("nan")

    @property
    def ci(self) -> tuple[float, float]:
        return wilson(self.k, self.n)

    def text(self) -> str:
        lo, hi = self.ci
        return f"{100 * self.p:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] (n={self.n})"

    def to_dict(self) -> dict[str, float | int]:
        lo, hi = self.ci
        return {"successes": self.k, "n": self.n, "rate": self.p, "ci95_low": lo,
                "ci95_high": hi}


@dataclass(frozen=True)
class LogisticFit:
    """P(survive | impulse J) = 1 / (1 + exp(-(a + b*J))); b < 0 when harder is worse."""

    a: float
    b: float
    n: int

    def p(self, j: np.ndarray | float) -> np.ndarray | float:
        return 1.0 / (1.0 + np.exp(-(self.a + self.b * np.asarray(j))))

    def impulse_at(self, p: float) -> float:
        """The impulse survived with probability p (J50 for 0.5, J90 for 0.9)."""
        if self.b >= 0 or not math.isfinite(self.b):
            return float("nan")
        return (math.log(p / (1 - p)) - self.a) / self.b


def fit_logistic(x: np.ndarray, y: np.ndarray, ridge: float = 1e-6,
                 iters: int = 100) -> LogisticFit:
    """Maximum-likelihood logistic regression of survival ``y`` (0/1) on impulse ``x``.

    Newton's method with a tiny ridge so that perfectly separated data (every push
    below some impulse survived, every one above fell) still gives a finite, steep fit
    instead of diverging.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    scale = float(np.std(x)) or 1.0
    xs = (x - x.mean()) / scale
    w = np.zeros(2)
    design = np.column_stack([np.ones_like(xs), xs])
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-(design @ w)))
        grad = design.T @ (y - p) - ridge * w
        hess = design.T @ (design * (p * (1 - p))[:, None]) + ridge * np.eye(2)
        step = np.linalg.solve(hess, grad)
        w += step
        if np.max(np.abs(step)) < 1e-10:
            break
    b = w[1] / scale
    a = w[0] - b * x.mean()
    return LogisticFit(float(a), float(b), int(x.size))


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value for ``b`` and ``c`` discordant pairs.

    Why exact: with the same pushes for two strategies only the pushes where they
    disagree carry information; under "no difference" each is a fair coin, so the
    p-value is the two-sided binomial tail of min(b, c) in b + c tosses (the
    chi-square form is wrong for the handfuls of discordant pairs we see).
    """
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got {b}, {c}")
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n  # exact ints: no overflow
    return min(1.0, 2.0 * tail)
