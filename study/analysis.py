"""The Monte Carlo's numbers: paired differences between strategies per
draw, their 90 % intervals, and which coefficients they depend on.

A draw is one set of loss coefficients run with every strategy (common
random numbers), so the difference of two strategies is taken within a
draw; a draw in which a strategy's run failed is left out of the
differences that involve that strategy (and counted).  Intervals are the
5th and 95th percentiles of the draws (linear interpolation between order
statistics); how well a few hundred draws fix those ends is a
distribution-free confidence range from the order statistics
(`end_ranges`).
"""

import numpy as np

LEVEL = 0.90
PAIRS = (("a", "c"), ("b", "c"), ("a", "e"), ("b", "e"), ("c", "e"))
HEADLINE = (("a", "c"), ("b", "c"))
QUANTITIES = (("E_electric", "electric energy from the wire"),
              ("E_hydraulic", "hydraulic energy into the pump line"))


def by_draw(metrics, tag="mc"):
    """{draw: {strategy: metrics}} of the runs tagged `tag` that did not fail."""
    out = {}
    for m in metrics:
        if m.get("tag") != tag or "error" in m or m.get("sample") is None:
            continue
        out.setdefault(m["sample"], {})[m["strategy"]] = m
    return out


def failures(metrics, tag="mc"):
    return [m for m in metrics if m.get("tag") == tag and "error" in m]


def interval(values, level=LEVEL):
    v = np.asarray(values, float)
    a = (1 - level) / 2
    return float(np.quantile(v, a)), float(np.quantile(v, 1 - a))


def quantile_range(values, p, confidence=LEVEL):
    """Where the p-quantile of the distribution the draws come from lies,
    with at least about `confidence`: between two order statistics of the
    draws, chosen by the binomial law of how many draws fall below it. It
    assumes nothing of the distribution; a percentile bootstrap of the same
    draws (tried first) covered only 83 to 89 % where it claimed 90 %, with
    200 draws of known distributions."""
    from scipy.stats import binom

    v = np.sort(np.asarray(values, float))
    n = v.size
    a = (1 - confidence) / 2
    j = int(max(binom.ppf(a, n, p), 1))  # 1-based: X_(j) <= the quantile ...
    k = int(min(binom.ppf(1 - a, n, p) + 1, n))  # ... <= X_(k)
    return float(v[j - 1]), float(v[k - 1])


def end_ranges(values, level=LEVEL, confidence=LEVEL):
    """The Monte Carlo error of the `level` interval's two ends: where each
    end of the distribution's interval lies, with `confidence`, from these
    draws: ((lo of lo, hi of lo), (lo of hi, hi of hi))."""
    a = (1 - level) / 2
    return quantile_range(values, a, confidence), quantile_range(values, 1 - a, confidence)


def summary(values, nominal=None, level=LEVEL):
    v = np.asarray(values, float)
    lo, hi = interval(v, level)
    out = {"n": int(v.size), "median": float(np.median(v)), "mean": float(np.mean(v)), "lo": lo, "hi": hi,
           "min": float(v.min()), "max": float(v.max())}
    if nominal is not None:
        out["nominal"] = float(nominal)
        out["nominal_inside"] = bool(lo <= nominal <= hi)
    return out


def paired(draws, x, y, quantity):
    """(draw indices, x - y of `quantity`) over the draws that have both."""
    keys = sorted(k for k, d in draws.items() if x in d and y in d)
    return keys, np.array([draws[k][x][quantity] - draws[k][y][quantity] for k in keys])


def values(draws, strategy, quantity):
    keys = sorted(k for k, d in draws.items() if strategy in d)
    return keys, np.array([draws[k][strategy][quantity] for k in keys])


def differences(metrics, nominal, tag="mc", pairs=PAIRS, quantities=QUANTITIES):
    """{(x, y, quantity): summary of x - y over the draws}, with the nominal
    runs' difference (`nominal`: {strategy: metrics}) and the relative
    difference (x - y) / y."""
    draws = by_draw(metrics, tag)
    out = {}
    for x, y in pairs:
        for q, _ in quantities:
            keys, d = paired(draws, x, y, q)
            if not len(d):
                continue
            _, base = paired_base(draws, keys, y, q)
            nom = nominal[x][q] - nominal[y][q] if x in nominal and y in nominal else None
            s = summary(d, nom)
            s["lo_range"], s["hi_range"] = end_ranges(d)
            s["above"] = float(np.mean(d > 0))
            rel = d / base
            nom_rel = nom / nominal[y][q] if nom is not None else None
            s["relative"] = summary(rel, nom_rel)
            out[(x, y, q)] = s
    return out


def paired_base(draws, keys, y, q):
    return keys, np.array([draws[k][y][q] for k in keys])


def per_strategy(metrics, nominal, tag="mc", quantities=("E_electric", "E_hydraulic", "wire_efficiency",
                                                          "efficiency", "peak_pump_pressure")):
    draws = by_draw(metrics, tag)
    out = {}
    for s in sorted({st for d in draws.values() for st in d}):
        for q in quantities:
            _, v = values(draws, s, q)
            out[(s, q)] = summary(v, nominal[s][q] if s in nominal else None)
    return out


def _ranks(x):
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(len(x))
    return r


def rank_correlation(x, y):
    """Spearman's rank correlation (no ties expected: continuous draws)."""
    rx, ry = _ranks(np.asarray(x, float)), _ranks(np.asarray(y, float))
    rx -= rx.mean()
    ry -= ry.mean()
    den = np.sqrt(np.sum(rx ** 2) * np.sum(ry ** 2))
    return float(np.sum(rx * ry) / den) if den > 0 else 0.0


def sensitivity(cases, metrics, x, y, quantity="E_electric", tag="mc"):
    """[(coefficient, rank correlation with x - y, slope of x - y per unit of
    the coefficient)] over the draws, largest correlation first.  `cases`
    are the Monte Carlo's cases (their parameters are the draws)."""
    draws = by_draw(metrics, tag)
    params = {}
    for c in cases:
        if c.tag == tag and c.sample is not None:
            params.setdefault(c.sample, c.parameters)
    keys, d = paired(draws, x, y, quantity)
    if len(d) < 3:
        return []
    out = []
    for name in sorted({k for k in params[keys[0]]}):
        v = np.array([params[k][name] for k in keys])
        if np.ptp(v) == 0:
            continue
        slope = float(np.polyfit(v, d, 1)[0])
        out.append((name, rank_correlation(v, d), slope))
    return sorted(out, key=lambda t: -abs(t[1]))
