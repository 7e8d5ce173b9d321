"""The between-group statistics of the study report.

- Welch's t-test, two-sided: `scipy.stats.ttest_ind(a, b, equal_var=False)`
  (Welch by default, not chosen by a variance test first: Delacre, Lakens &
  Leys 2017).
- Hedges' g = d * J with d = (mean_test - mean_control) / s_pooled,
  s_pooled = sqrt(((n1-1) s1^2 + (n2-1) s2^2) / (n1+n2-2)) and
  J = 1 - 3 / (4 (n1+n2) - 9); its 95% CI is g -/+ 1.96 SE with
  SE = sqrt((n1+n2)/(n1 n2) + g^2 / (2 (n1+n2))) (Hedges & Olkin 1985, the
  normal approximation).
- Mann-Whitney U, two-sided, `method="auto"` (exact for small samples without
  ties): U is the test group's statistic.

Every function takes plain sequences and returns None for a figure that does
not exist (fewer than 2 values a group, zero variance).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

Z_95 = 1.959963984540054


@dataclass(frozen=True)
class Comparison:
    """One measure compared between the test and control groups."""

    measure: str
    mean_test: float | None
    mean_control: float | None
    sd_test: float | None
    sd_control: float | None
    n_test: int
    n_control: int
    t: float | None
    df: float | None
    p: float | None
    hedges_g: float | None
    g_ci: tuple[float, float] | None
    mwu_u: float | None
    mwu_p: float | None
    alpha: float | None

    def to_dict(self) -> dict[str, object]:
        return {
            "measure": self.measure,
            "mean_test": self.mean_test,
            "mean_control": self.mean_control,
            "sd_test": self.sd_test,
            "sd_control": self.sd_control,
            "n_test": self.n_test,
            "n_control": self.n_control,
            "t": self.t,
            "df": self.df,
            "p": self.p,
            "hedges_g": self.hedges_g,
            "g_ci": None if self.g_ci is None else list(self.g_ci),
            "mwu_u": self.mwu_u,
            "mwu_p": self.mwu_p,
            "alpha": self.alpha,
        }


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def mean_sd(xs: Sequence[float]) -> tuple[float | None, float | None]:
    """Mean and sample SD (ddof 1) of `xs`; None for what is undefined (no value, one value)."""
    if not xs:
        return None, None
    sd = float(np.std(xs, ddof=1)) if len(xs) >= 2 else None
    return float(np.mean(xs)), sd


def hedges_g(a: Sequence[float], b: Sequence[float]) -> tuple[float, tuple[float, float]] | None:
    """Hedges' g of a over b and its 95% CI (module doc); None if undefined."""
    n1, n2 = len(a), len(b)
    if n1 < 2 or n2 < 2:
        return None
    s1, s2 = float(np.var(a, ddof=1)), float(np.var(b, ddof=1))
    pooled = math.sqrt(((n1 - 1) * s1 + (n2 - 1) * s2) / (n1 + n2 - 2))
    if pooled == 0.0:
        return None
    d = (float(np.mean(a)) - float(np.mean(b))) / pooled
    g = d * (1.0 - 3.0 / (4.0 * (n1 + n2) - 9.0))
    se = math.sqrt((n1 + n2) / (n1 * n2) + g * g / (2.0 * (n1 + n2)))
    return g, (g - Z_95 * se, g + Z_95 * se)


def compare(
    measure: str, test: Sequence[float], control: Sequence[float], alpha: float | None = None
) -> Comparison:
    """Every between-group figure of one measure (one value per participant)."""
    mt, st = mean_sd(test)
    mc, sc = mean_sd(control)
    t = df = p = u = up = None
    if len(test) >= 2 and len(control) >= 2 and (np.var(test) > 0 or np.var(control) > 0):
        with warnings.catch_warnings():
            # Nearly identical groups: scipy warns of precision loss and still answers.
            warnings.simplefilter("ignore", RuntimeWarning)
            res = stats.ttest_ind(a=list(test), b=list(control), equal_var=False)
        t, p, df = _finite(res.statistic), _finite(res.pvalue), _finite(res.df)
    if test and control and len(set(test) | set(control)) > 1:
        mw = stats.mannwhitneyu(x=list(test), y=list(control), alternative="two-sided")
        u, up = _finite(mw.statistic), _finite(mw.pvalue)
    g = hedges_g(test, control)
    return Comparison(
        measure=measure,
        mean_test=mt,
        mean_control=mc,
        sd_test=st,
        sd_control=sc,
        n_test=len(test),
        n_control=len(control),
        t=t,
        df=df,
        p=p,
        hedges_g=None if g is None else g[0],
        g_ci=None if g is None else g[1],
        mwu_u=u,
        mwu_p=up,
        alpha=alpha,
    )


def mean_ci(xs: Sequence[float]) -> tuple[float, float, float] | None:
    """Mean and its 95% t interval (None for no values; a zero-width band for one)."""
    if not xs:
        return None
    m = float(np.mean(xs))
    if len(xs) < 2:
        return m, m, m
    half = float(stats.t.ppf(0.975, len(xs) - 1)) * float(np.std(xs, ddof=1)) / math.sqrt(len(xs))
    return m, m - half, m + half
