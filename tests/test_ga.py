"""The GA's selection, elitism, mutation and determinism."""
import numpy as np
import pytest

from evolve.ga import GA


def test_best_parents_reproduce_and_the_best_is_copied_unmutated():
    ga = GA(population=80, parents=20, mutation_rate=0.02, seed=1)
    state = ga.initial(1000)
    fitness = np.random.default_rng(0).random(80)
    nxt = ga.next(state, fitness)
    order = np.argsort(-fitness)
    assert nxt.generation == 1
    assert np.array_equal(nxt.population[0], state.population[order[0]])
    # every child is its parent (offspring k from parent k mod 20) with ~2% of bits flipped
    parents = order[np.arange(80) % 20]
    flipped = (nxt.population != state.population[parents]).mean(axis=1)
    assert flipped[0] == 0
    assert 0.01 < flipped[1:].mean() < 0.03
    assert np.all(flipped[1:] < 0.06)


def test_ties_rank_by_index_and_runs_are_reproducible():
    ga = GA(population=8, parents=2, seed=3)
    assert list(ga.ranking(np.array([1, 2, 2, 0, 2, 1, 0, 0]))[:3]) == [1, 2, 4]
    s = ga.initial(64)
    a = ga.next(s, np.arange(8.0))
    b = ga.next(s, np.arange(8.0))
    assert np.array_equal(a.population, b.population)
    c = GA(population=8, parents=2, seed=4).next(s, np.arange(8.0))
    assert not np.array_equal(a.population, c.population)


def test_parents_must_fit_the_population():
    with pytest.raises(ValueError, match="parents"):
        GA(population=4, parents=5)
