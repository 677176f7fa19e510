"""The solver's settings: out-of-range values refused with the range, the single source of defaults,
round trips and resolution."""

import pytest

import decpomdp as dp
from decpomdp.solver import Settings, SettingsError


# -- settings ----------------------------------------------------------------------------------
@pytest.mark.parametrize("fields,message", [
    ({"nodes": 2.5}, "nodes must be an integer, got 2.5"),
    ({"nodes": 0}, "nodes must be >= 1, got 0"),
    ({"nodes": [2, 0]}, "nodes must be >= 1, got 0"),
    ({"restarts": 0}, "restarts must be >= 1"),
    ({"seed": -1}, "seed must be >= 0"),
    ({"max_iter": -1}, "max_iter must be >= 0, got -1"),
    ({"tol": float("nan")}, "tol must be finite, got nan"),
    ({"floor": -0.5}, r"floor must be in \[0, 1\), got -0.5"),
    ({"floor": 2}, r"floor must be in \[0, 1\), got 2.0"),
    ({"discount": 1.0}, r"discount must be in \(0, 1\), got 1.0"),
    ({"method": "linear"}, "method must be one of"),
])
def test_settings_refuse_out_of_range_values_with_the_range(fields, message):
    with pytest.raises(SettingsError, match=message):
        Settings(**fields)
    with pytest.raises(SettingsError, match=message):
        dp.solve(dp.models.dectiger(), **fields)


def test_settings_are_the_single_source_of_defaults():
    s = Settings()
    assert (s.nodes, s.restarts, s.seed, s.max_iter, s.tol, s.floor, s.method, s.discount) == (
        3, 10, 0, 5000, 1e-8, 0.0, "auto", None)
    assert dp.em.DEFAULT_MAX_ITER == s.max_iter and dp.em.DEFAULT_TOL == s.tol
    from decpomdp.cli import build_parser

    solve_help = " ".join(build_parser()._subparsers._group_actions[0].choices["solve"].format_help().split())
    assert "(default 3)" in solve_help and "(default 5000)" in solve_help and "(default 1e-08" in solve_help
    with pytest.raises(TypeError, match="unexpected keyword argument 'nodez'"):
        dp.solve(dp.models.dectiger(), nodez=2)
    with pytest.raises(SettingsError, match="unknown settings \\['nodez'\\]"):
        Settings.from_dict({"nodez": 2})


def test_settings_round_trip_and_resolution():
    m = dp.models.dectiger()
    s = Settings(nodes=(2, 3), seed=None)
    r = s.resolved(m)
    assert isinstance(r.seed, int) and r.discount == 0.9 and r.nodes == (2, 3)
    assert Settings.from_dict(r.to_dict()) == r
    assert r.differences(r.replace(restarts=4)) == [("restarts", 10, 4)]
