"""Aggregate statistics over runs x tasks score matrices, as thin wrappers of rliable.

rliable (Agarwal et al., 2021) is the standard for reporting few-seed RL results: interquartile
mean, optimality gap and probability of improvement with stratified-bootstrap confidence
intervals. Each function here takes plain numpy score matrices of shape (runs, tasks), with
scores normalised so that 1 = expert (D4RL normalised score / 100), and returns plain floats.

Reproducibility: rliable's bootstrap classes draw their resampling indices from numpy's *global*
generator (``np.random.choice`` in ``StratifiedBootstrap.update_indices``), not only from the
``random_state`` they are given, so every function seeds both and restores the global state after.
"""

from __future__ import annotations

import contextlib
import math
import warnings

import numpy as np

REPS = 2000  # bootstrap replications used by the report (rliable's own default is 50000)
SEED = 0  # np.random.RandomState(SEED) for every bootstrap
CONFIDENCE = 0.95
METRICS = ("Median", "IQM", "Mean", "Optimality gap")  # rliable's order in its interval plots


def _rliable():
    """rliable's ``library`` and ``metrics`` modules, or ImportError saying how to install them."""
    try:
        from rliable import library, metrics  # here, not at the top: rliable is the optional `reports` extra
    except ModuleNotFoundError as error:
        raise ImportError(
            f"rliable is not installed ({error}); install it with `pip install rliable` "
            "(or `pip install -e .[reports]`)"
        ) from error
    except TypeError as error:
        # arch 7.2 (rliable's bootstrap) fails to import under pandas 3 (deprecate_kwarg changed)
        raise ImportError(
            f"rliable's dependency arch failed to import ({error}): it needs pandas < 3; "
            "pip install 'pandas<3' (constraints.txt pins 2.3.3)"
        ) from error
    return library, metrics


def available() -> tuple[bool, str]:
    """(True, "") if rliable imports, else (False, the ImportError's message)."""
    try:
        _rliable()
    except ImportError as error:
        return False, str(error)
    return True, ""


@contextlib.contextmanager
def _seeded_global_rng(seed: int):
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            # arch deprecates random_state in favour of a Generator; rliable still passes it.
            warnings.simplefilter("ignore", FutureWarning)
            yield
    finally:
        np.random.set_state(state)


def _check_matrix(name: str, scores) -> np.ndarray:
    scores = np.asarray(scores, dtype=float)
    if scores.ndim != 2 or scores.shape[0] < 1 or scores.shape[1] < 1:
        raise ValueError(f"{name}: expected a (runs, tasks) score matrix, got shape {scores.shape}")
    if not np.all(np.isfinite(scores)):
        raise ValueError(f"{name}: scores must be finite (a run without a score belongs out of the matrix)")
    return scores


def aggregate_metrics(score_matrices: dict[str, np.ndarray], reps: int = REPS,
                      seed: int = SEED) -> dict[str, dict[str, tuple[float, float, float]]]:
    """{algorithm: {metric: (point, ci_low, ci_high)}} for METRICS, stratified bootstrap over runs."""
    library, metrics = _rliable()

    def all_metrics(scores):
        return np.array([metrics.aggregate_median(scores), metrics.aggregate_iqm(scores),
                         metrics.aggregate_mean(scores), metrics.aggregate_optimality_gap(scores, gamma=1)])

    out = {}
    for algorithm, scores in score_matrices.items():
        scores = _check_matrix(algorithm, scores)
        # One call per algorithm, each from the same seed, so an algorithm's interval does not
        # depend on which other algorithms are in the report.
        with _seeded_global_rng(seed):
            points, intervals = library.get_interval_estimates(
                {algorithm: scores}, all_metrics, reps=reps, confidence_interval_size=CONFIDENCE,
                random_state=np.random.RandomState(seed))
        out[algorithm] = {name: (float(points[algorithm][i]), float(intervals[algorithm][0, i]),
                                 float(intervals[algorithm][1, i])) for i, name in enumerate(METRICS)}
    return out


def _percentile_interval(boot: np.ndarray) -> tuple[float, float]:
    """The CONFIDENCE percentile interval of bootstrap replicates (the percentile method)."""
    alpha = 100 * (1 - CONFIDENCE) / 2
    low, high = np.percentile(boot, [alpha, 100 - alpha])
    return float(low), float(high)


def _poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 per task (the Mann-Whitney U over n m), averaged over tasks;
    x (..., n, tasks), y (..., m, tasks) -> (...)."""
    gt = (x[..., :, None, :] > y[..., None, :, :]).mean(axis=(-3, -2))
    eq = (x[..., :, None, :] == y[..., None, :, :]).mean(axis=(-3, -2))
    return (gt + 0.5 * eq).mean(axis=-1)


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray, reps: int = REPS,
                               seed: int = SEED) -> tuple[float, float, float]:
    """P(X > Y) averaged over tasks (rliable's metric: Mann-Whitney per task), with a stratified-
    bootstrap percentile CI (runs resampled within each task, X and Y independently). The
    bootstrap is vectorised here: rliable's loop calls scipy's Mann-Whitney once per replicate
    and task pair, about 100x slower; the point estimate is rliable's own."""
    _, metrics = _rliable()
    scores_x, scores_y = _check_matrix("scores_x", scores_x), _check_matrix("scores_y", scores_y)
    if scores_x.shape[1] != scores_y.shape[1]:
        raise ValueError(f"probability_of_improvement: task counts differ ({scores_x.shape[1]} vs {scores_y.shape[1]})")
    point = float(metrics.probability_of_improvement(scores_x, scores_y))
    rng = np.random.RandomState(seed)
    tasks = np.arange(scores_x.shape[1])
    boot = _poi(scores_x[rng.randint(0, scores_x.shape[0], (reps, *scores_x.shape)), tasks],
                scores_y[rng.randint(0, scores_y.shape[0], (reps, *scores_y.shape)), tasks])
    low, high = _percentile_interval(boot)
    return point, low, high


def _bootstrap_means(scores: np.ndarray, reps: int, rng: np.random.RandomState) -> np.ndarray:
    """``reps`` bootstrap means of a 1-D score vector (its seeds resampled with replacement)."""
    return scores[rng.randint(0, len(scores), (reps, len(scores)))].mean(axis=1)


def _one_d(name: str, scores) -> np.ndarray:
    scores = np.asarray(scores, dtype=float)
    if scores.ndim != 1 or len(scores) == 0:
        raise ValueError(f"{name}: expected a non-empty 1-D vector of per-seed scores, got shape {scores.shape}")
    if not np.all(np.isfinite(scores)):
        raise ValueError(f"{name}: scores must be finite, got {scores.tolist()}")
    return scores


def mean_ci(scores, reps: int = REPS, seed: int = SEED) -> tuple[float, float, float]:
    """The mean of per-seed scores with its 95% percentile-bootstrap CI (seeds resampled). With few
    seeds the interval is coarse (two seeds: it spans them); it is reported, not hidden."""
    scores = _one_d("scores", scores)
    boot = _bootstrap_means(scores, reps, np.random.RandomState(seed))
    low, high = _percentile_interval(boot)
    return float(scores.mean()), low, high


def difference_of_means_ci(scores_x, scores_y, reps: int = REPS, seed: int = SEED) -> tuple[float, float, float]:
    """mean(x) - mean(y) with its 95% percentile-bootstrap CI, x's and y's seeds resampled
    independently (stratified: two groups of runs); e.g. a regret, best α's scores minus a method's."""
    x, y = _one_d("scores_x", scores_x), _one_d("scores_y", scores_y)
    rng = np.random.RandomState(seed)
    boot = _bootstrap_means(x, reps, rng) - _bootstrap_means(y, reps, rng)
    low, high = _percentile_interval(boot)
    return float(x.mean() - y.mean()), low, high


def mean_interval(scores, reps: int = REPS, seed: int = SEED) -> tuple[float, float] | None:
    """:func:`mean_ci`'s 95% interval alone, or None for fewer than 2 seeds (one seed gives no
    interval): what a report's verdict rules read."""
    return None if len(scores) < 2 else mean_ci(scores, reps, seed)[1:]


def difference_interval(scores_x, scores_y, reps: int = REPS, seed: int = SEED) -> tuple[float, float] | None:
    """:func:`difference_of_means_ci`'s 95% interval alone, or None when a side has fewer than 2 seeds."""
    if len(scores_x) < 2 or len(scores_y) < 2:
        return None
    return difference_of_means_ci(scores_x, scores_y, reps, seed)[1:]


def resampled_interval(statistic, groups: list, reps: int = REPS, seed: int = SEED) -> tuple[float, float] | None:
    """The 95% percentile-bootstrap interval of ``statistic(*groups)`` with each group's members (a side's
    seeds: runs, curves, scores) resampled with replacement, the groups apart (stratified), by the draws
    of :func:`mean_ci` and :func:`difference_of_means_ci`: ``np.random.RandomState(seed)``, each group's
    ``reps`` resamples in turn. For ``statistic`` the mean (of two groups, the difference of means) it
    gives their intervals. None when a group has fewer than 2 members (resampling one gives it back:
    no interval). ``statistic`` takes one list per group; e.g. the slope of a gap between two sides'
    mean learning curves (``d4rl_decisions.trend``)."""
    groups = [list(g) for g in groups]
    if not groups or any(len(g) < 2 for g in groups):
        return None
    rng = np.random.RandomState(seed)
    draws = [rng.randint(0, len(g), (reps, len(g))) for g in groups]
    boot = np.array([statistic(*([g[i] for i in d[r]] for g, d in zip(groups, draws))) for r in range(reps)])
    return _percentile_interval(boot)


#: the two-sided 95% quantile of the normal distribution, as :func:`seeds_needed` rounds it
NORMAL_95 = 1.96


def seeds_needed(x, y, threshold: float) -> int | None:
    """Seeds per side that would make a 95% normal interval of today's spread exclude ``threshold`` at
    today's mean (of mean(x) - mean(y) when ``y`` is given): the smallest n with
    NORMAL_95 * sd * sqrt(k / n) < |gap| (k = 2 sides for a difference, 1 for a threshold). None when
    the gap is 0 or a side has < 2 seeds."""
    if len(x) < 2 or (y is not None and len(y) < 2):
        return None
    gap = (np.mean(x) - (np.mean(y) if y is not None else 0.0)) - threshold
    sds = [np.std(x, ddof=1)] + ([np.std(y, ddof=1)] if y is not None else [])
    spread = math.sqrt(sum(s * s for s in sds))             # sd of the difference of two means, times sqrt(n)
    if gap == 0:
        return None
    return max(2, math.ceil((NORMAL_95 * spread / abs(gap)) ** 2))
