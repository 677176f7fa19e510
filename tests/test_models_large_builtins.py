"""Large built-ins build in linear time and are described with exact numbers.

``partition_cells`` ran one depth-first search per sensor (quadratic: 2,000
sensors took 80 s) and ``sensor_network`` copied every variable into every
factor; ``n_states`` wrapped to 0 in numpy's int64 beyond 4**31 target
values.  Timings are checked in a child process with a generous limit, so
that a regression fails instead of running for hours.
"""

import pytest
import subprocess
import sys

import networkx as nx

import decpomdp as dp
from decpomdp.cli import main
from decpomdp.models.builtins import sensors


def test_partition_cells_searches_each_component_once(monkeypatch):
    calls = []
    search = nx.edge_dfs

    def counted(graph, start):
        calls.append(start)
        return search(graph, start)

    monkeypatch.setattr(sensors.nx, "edge_dfs", counted)
    g = nx.disjoint_union(sensors.chain(50), sensors.chain(7))
    parts = sensors.partition_cells(g, 3)
    assert calls == [0, 50]  # one search per connected component, not one per sensor
    # 49 cells of the first chain, then the 6 of the second, cut into groups of 3
    assert [len(p) for p in parts] == [3] * 18 + [1]
    assert parts[0] == [(0, 1), (1, 2), (2, 3)] and parts[16] == [(48, 49), (50, 51), (51, 52)]
    assert parts[-1] == [(55, 56)]


@pytest.mark.slow
def test_a_chain_of_20000_sensors_builds_within_a_minute():
    code = ("import time; from decpomdp.models import get; t = time.perf_counter(); m = get('sensors-chain:20000'); "
            "print(m.n_agents, len(m.states), len(m.rewards), round(time.perf_counter() - t, 1))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    agents, targets, cells, _ = done.stdout.split()
    # 19,999 cells cut into territories of 3: 6,667 targets
    assert (agents, targets, cells) == ("20000", "6667", "19999")


def test_the_number_of_states_of_a_large_factored_model_is_exact(capsys):
    m = dp.models.get("sensors-chain:100")  # 33 targets of 3 cells + elsewhere: 4**33 joint states
    assert m.n_states == 4 ** 33 and m.n_states > 0
    assert main(["info", "sensors-chain:100"]) == 0
    out = capsys.readouterr().out
    assert "states:       about 10^19 (t0:4 x t1:4 x t2:4 x t3:4 x t4:4 x t5:4 x t6:4 x t7:4 x ... (33 variables) x " \
           "t31:4 x t32:4)" in out
    assert "actions:      2 3 (x98) 2\n" in out and "observations: 2 (x100)\n" in out
