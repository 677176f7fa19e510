"""Derived objects are cached on the model and freed with it."""

import gc
import pickle
import weakref

import decpomdp as dp
from decpomdp.models import cache


def test_a_solved_model_is_freed_with_its_caches():
    m = dp.models.dectiger()
    ref = weakref.ref(m)
    dp.solve(m, nodes=2, restarts=1, max_iter=3)
    assert cache.cached(m) > 0
    del m
    gc.collect()
    assert ref() is None


def test_pickled_model_leaves_its_caches_behind():
    m = dp.models.dectiger()
    policy = dp.random_policy(m, nodes=2, seed=0)
    value = dp.evaluate(m, policy)
    assert cache.cached(m) > 0
    copy = pickle.loads(pickle.dumps(m))
    assert cache.STORE not in copy.__dict__ and cache.cached(copy) == 0
    assert dp.evaluate(copy, policy) == value


def test_plans_are_shared_by_policies_of_one_structure_and_rebuilt_after_clear():
    m = dp.models.dectiger()
    a, b = dp.random_policy(m, nodes=2, seed=0), dp.random_policy(m, nodes=2, seed=1)
    assert dp.plan(m, a) is dp.plan(m, b)
    assert dp.plan(m, a) is not dp.plan(m, dp.random_policy(m, nodes=3, seed=0))
    first = dp.plan(m, a)
    cache.clear(m)
    assert cache.cached(m) == 0 and dp.plan(m, a) is not first
