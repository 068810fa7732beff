"""The cross-entropy method over hybrid plans: per step a discrete (skill, object) choice and continuous
skill parameters. It knows nothing of the model: it minimises ``cost_fn(plans) -> costs`` over batches of
candidates (the mbrl-lib pattern), so any cost (a learned model's rollout, a closed-form test cost) fits.

Per step h the sampling distribution is a categorical over the allowed (skill, object) pairs and, per
(skill, object) pair, an independent Gaussian over the skill's parameters clipped to its bounds. Each iteration draws
``population`` plans, keeps the ``elites`` cheapest, and refits (with ``smoothing`` towards the old
distribution, and a floor on the probabilities so no pair dies out early).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class Plans:
    """A batch of N plans of H steps."""

    skill: np.ndarray  # (N, H) int
    obj: np.ndarray  # (N, H) int, index into the caller's object list
    params: np.ndarray  # (N, H, P) float

    def __len__(self) -> int:
        return len(self.skill)

    def take(self, idx: np.ndarray) -> Plans:
        return Plans(self.skill[idx], self.obj[idx], self.params[idx])


@dataclass(frozen=True)
class CEMConfig:
    horizon: int = 1
    population: int = 256
    iterations: int = 4
    elites: int = 16
    smoothing: float = 0.2  # weight of the old distribution in a refit
    min_prob: float = 0.02  # floor on each allowed pair's probability (before renormalising)
    min_std: float = 0.01  # relative to each parameter's range
    seed: int = 0

    def __post_init__(self) -> None:
        if self.horizon < 1 or self.population < 2 or self.iterations < 1:
            raise ValueError(f"horizon, population, iterations must be >= 1, 2, 1: got {self.horizon}, "
                             f"{self.population}, {self.iterations}")
        if not 1 <= self.elites <= self.population:
            raise ValueError(f"elites must be in [1, population={self.population}], got {self.elites}")
        if not 0.0 <= self.smoothing < 1.0:
            raise ValueError(f"smoothing must be in [0, 1), got {self.smoothing}")


@dataclass
class CEMResult:
    best: Plans  # the single best plan (N = 1)
    best_cost: float
    evaluated: int
    history: list[float]  # best cost after each iteration


def cem(cost_fn: Callable[[Plans], np.ndarray], allowed: np.ndarray, low: np.ndarray, high: np.ndarray,
        cfg: CEMConfig = CEMConfig()) -> CEMResult:
    """Minimise ``cost_fn`` over plans.

    allowed: (S, O) bool, which (skill, object) pairs may be chosen (the same at every step);
    low, high: (S, P) parameter bounds per skill (equal bounds fix a parameter).
    """
    allowed = np.asarray(allowed, dtype=bool)
    n_skills, n_obj = allowed.shape
    if not allowed.any():
        raise ValueError("no (skill, object) pair is allowed: nothing to plan over")
    low, high = np.asarray(low, float), np.asarray(high, float)
    if low.shape != high.shape or low.shape[0] != n_skills or (high < low).any():
        raise ValueError(f"bounds must be (skills={n_skills}, P) with low <= high, got {low.shape}, {high.shape}")
    rng = np.random.default_rng(cfg.seed)
    h = cfg.horizon
    flat_allowed = allowed.reshape(-1)
    probs = np.tile(flat_allowed / flat_allowed.sum(), (h, 1))  # (H, S*O)
    span = high - low
    # One Gaussian per (step, skill, object): where a goal moves several objects in an order that does not matter,
    # elites disagree on which object a step acts on, and one Gaussian per (step, skill) averaged their parameters
    # (a push per object in its own direction became a push in none of them).
    mean = np.tile(((low + high) / 2)[:, None], (h, 1, n_obj, 1))  # (H, S, O, P)
    std = np.tile((span / 2)[:, None], (h, 1, n_obj, 1))
    best: Plans | None = None
    best_cost, history, evaluated = np.inf, [], 0
    for _ in range(cfg.iterations):
        pair = np.stack([rng.choice(len(flat_allowed), cfg.population, p=probs[k]) for k in range(h)], 1)
        skill, obj = pair // n_obj, pair % n_obj  # (N, H)
        mu = mean[np.arange(h), skill, obj]  # (N, H, P)
        sd = std[np.arange(h), skill, obj]
        params = np.clip(mu + sd * rng.standard_normal(mu.shape), low[skill], high[skill])
        plans = Plans(skill, obj, params)
        if best is not None:  # keep the incumbent in the population
            plans.skill[0], plans.obj[0], plans.params[0] = best.skill[0], best.obj[0], best.params[0]
        costs = np.asarray(cost_fn(plans), dtype=float)
        if costs.shape != (cfg.population,):
            raise ValueError(f"cost_fn returned shape {costs.shape}, expected ({cfg.population},)")
        evaluated += cfg.population
        order = np.argsort(costs)
        elite = order[: cfg.elites]
        if costs[order[0]] < best_cost:
            best_cost, best = float(costs[order[0]]), plans.take(order[:1])
        history.append(best_cost)
        counts = np.zeros_like(probs)
        for k in range(h):
            np.add.at(counts[k], pair[elite, k], 1.0)
        new = counts / cfg.elites
        new = np.maximum(new, cfg.min_prob) * flat_allowed
        new /= new.sum(1, keepdims=True)
        probs = cfg.smoothing * probs + (1 - cfg.smoothing) * new
        for k in range(h):
            for s, o in set(zip(skill[elite, k].tolist(), obj[elite, k].tolist(), strict=True)):
                sel = elite[(skill[elite, k] == s) & (obj[elite, k] == o)]
                m, d = params[sel, k].mean(0), params[sel, k].std(0)
                mean[k, s, o] = cfg.smoothing * mean[k, s, o] + (1 - cfg.smoothing) * m
                std[k, s, o] = np.maximum(cfg.smoothing * std[k, s, o] + (1 - cfg.smoothing) * d,
                                          cfg.min_std * span[s])
    assert best is not None
    return CEMResult(best, best_cost, evaluated, history)
