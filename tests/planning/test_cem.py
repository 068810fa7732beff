import numpy as np
import pytest

from rdmemory.planning.cem import CEMConfig, Plans, cem

LOW = np.array([[-1.0, -1.0], [0.0, 0.0], [-2.0, -2.0]])
HIGH = np.array([[1.0, 1.0], [1.0, 1.0], [2.0, 2.0]])


def test_finds_the_optimum_of_a_closed_form_cost():
    """Optimum: step 0 = skill 1 on object 2 with params (0.3, 0.7); step 1 = skill 2 on object 0 at (-1, 1.5)."""
    target = [(1, 2, np.array([0.3, 0.7])), (2, 0, np.array([-1.0, 1.5]))]

    def cost(p: Plans) -> np.ndarray:
        c = np.zeros(len(p))
        for h, (s, o, x) in enumerate(target):
            c += (p.skill[:, h] != s) + (p.obj[:, h] != o) + ((p.params[:, h] - x) ** 2).sum(1)
        return c

    res = cem(cost, np.ones((3, 4), bool), LOW, HIGH, CEMConfig(horizon=2, population=400, iterations=8, elites=20))
    assert res.best.skill[0].tolist() == [1, 2] and res.best.obj[0].tolist() == [2, 0]
    np.testing.assert_allclose(res.best.params[0, 0], [0.3, 0.7], atol=0.05)
    np.testing.assert_allclose(res.best.params[0, 1], [-1.0, 1.5], atol=0.05)
    assert res.best_cost < 0.01 and res.evaluated == 3200
    assert all(a >= b for a, b in zip(res.history, res.history[1:], strict=False))  # never forgets the incumbent


def test_each_object_gets_its_own_parameters_where_the_steps_order_is_free():
    """Four objects, each to be pushed once with its own parameters, in any order (the reveal-boundary goal's shape:
    a push per object, each in its own direction). The optimum costs 0 in every order, so elites disagree on which
    object comes at which step: a distribution shared by the objects at a step averages their targets."""
    targets = np.array([[0.8, 0.2], [-0.8, 0.9], [0.1, -0.7], [-0.5, -0.2]])

    def cost(p: Plans) -> np.ndarray:
        missing = np.array([[(p.obj[n] != o).all() for o in range(4)] for n in range(len(p))]).sum(1)
        off = ((p.params - targets[p.obj]) ** 2).sum(-1).sum(1) + (p.skill != 0).sum(1)
        return missing + off

    allowed = np.zeros((3, 4), bool)
    allowed[0] = True
    for seed in range(3):
        res = cem(cost, allowed, LOW, HIGH, CEMConfig(horizon=4, population=256, iterations=6, seed=seed))
        assert sorted(res.best.obj[0].tolist()) == [0, 1, 2, 3], res.best
        assert res.best_cost < 0.1, (seed, res.best_cost, res.best)  # shared per step: 0.18, 0.10, 0.53


def test_disallowed_pairs_are_never_sampled():
    allowed = np.zeros((3, 4), bool)
    allowed[0, 1] = allowed[2, 3] = True
    seen = set()

    def cost(p: Plans) -> np.ndarray:
        seen.update(zip(p.skill[:, 0].tolist(), p.obj[:, 0].tolist(), strict=True))
        return p.params[:, 0, 0]

    cem(cost, allowed, LOW, HIGH, CEMConfig(population=64, iterations=3, elites=4))
    assert seen <= {(0, 1), (2, 3)}


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="no .* pair is allowed"):
        cem(lambda p: np.zeros(len(p)), np.zeros((3, 2), bool), LOW, HIGH)
    with pytest.raises(ValueError, match="cost_fn returned shape"):
        cem(lambda p: np.zeros(3), np.ones((3, 2), bool), LOW, HIGH, CEMConfig(population=8, elites=2))
    with pytest.raises(ValueError, match="elites"):
        CEMConfig(population=8, elites=9)
