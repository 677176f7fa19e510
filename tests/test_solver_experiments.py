"""Running experiments through the API: anytime runs, exact resumption from
checkpoints, interruption at awkward moments, parallel restarts (local
processes and a real Dask LocalCluster) and the pictures."""

import json

import numpy as np
import pytest

import decpomdp as dp
from builders import CtrlC
from decpomdp.inference import reference_value
from decpomdp.em import run_em
from decpomdp.solver import CheckpointError, Checkpointer, load_checkpoint, resume, solve, start_policy

MODEL = dp.models.dectiger()
#: A small solve: 4 restarts of 2-node controllers, 60 iterations each of plain
#: EM, never stopped early by the tolerance (so every run has 61 records; the
#: accelerated runs' resumption and workers are in test_em_accelerate.py).
SMALL = dict(nodes=2, restarts=4, seed=3, max_iter=60, tol=-1.0, accelerate="none", algorithm="em")


def tables(policy):
    return [(c.nu, c.pi, c.lam) for c in policy.controllers]


def assert_same_policy(p, q):
    """Bitwise equality of every table (not just close)."""
    for (a, b, c), (x, y, z) in zip(tables(p), tables(q)):
        assert np.array_equal(a, x) and np.array_equal(b, y) and np.array_equal(c, z)


@pytest.fixture(scope="module")
def reference():
    return solve(MODEL, **SMALL)


# -- runs ---------------------------------------------------------------------------
def test_run_em_continued_from_any_state_is_bitwise_the_uninterrupted_run():
    start = dp.random_policy(MODEL, 3, seed=11)
    states = []
    full = run_em(MODEL, start, max_iter=50, tol=-1, on_state=states.append, accelerate="none")
    assert [s.iteration for s in states] == list(range(1, 52))
    cut = states[22]  # after iteration 22, the policy entering iteration 23
    again = run_em(MODEL, None, max_iter=50, tol=-1, state=cut, accelerate="none")
    assert_same_policy(again.policy, full.policy)
    assert again.value == full.value and len(again.history) == 51
    assert [r.likelihood for r in again.history] == [r.likelihood for r in full.history]
    # The resumed clock continues from the saved records.
    seconds = [r.seconds for r in again.history]
    assert all(b >= a for a, b in zip(seconds, seconds[1:]))
    assert seconds[23] >= cut.history[22].seconds


def test_a_run_ended_by_the_tolerance_stays_ended_when_resumed():
    start = dp.random_policy(MODEL, 2, seed=0)
    full = run_em(MODEL, start, max_iter=400, tol=1e-3)
    assert full.stopped == "tolerance" and full.state.stopped == "tolerance"
    again = run_em(MODEL, None, max_iter=400, tol=1e-3, state=full.state)
    assert len(again.history) == len(full.history) and again.stopped == "tolerance"
    assert_same_policy(again.policy, full.policy)


# -- solve: interruption and resumption ----------------------------------------------
def test_interrupted_then_resumed_solve_equals_the_uninterrupted_one(tmp_path, reference):
    path = tmp_path / "ck.json"
    ctrl_c = CtrlC(2, 37)
    first = solve(MODEL, **SMALL, callback=ctrl_c, checkpoint=path, checkpoint_every=10)
    assert first.interrupted
    assert [r.restart for r in first.runs] == [0, 1, 2]
    assert [r.stopped for r in first.runs] == ["max_iter", "max_iter", "interrupted"]
    # Anytime: the best so far is the best record reported, and its exact value.
    assert first.value == pytest.approx(max(v for _, _, v in ctrl_c.seen), rel=1e-10)
    assert first.value == pytest.approx(reference_value(MODEL, first.policy), rel=1e-12)  # brute force

    ck = load_checkpoint(path)
    assert sorted(ck.finished) == [0, 1] and sorted(ck.partial) == [2]
    assert ck.partial[2].iteration == 38 and len(ck.partial[2].records) == 38
    assert ck.finished[1].value == reference.runs[1].value
    assert ck.elapsed > 0

    again = resume(MODEL, path)
    assert not again.interrupted
    assert_same_policy(again.policy, reference.policy)
    assert [r.value for r in again.runs] == [r.value for r in reference.runs]
    assert [len(r.history) for r in again.runs] == [61] * 4
    run2 = again.runs[2].history
    assert [r.likelihood for r in run2] == [r.likelihood for r in reference.runs[2].history]
    assert all(b.seconds >= a.seconds for a, b in zip(run2, run2[1:]))
    assert load_checkpoint(path).complete


def test_interruption_between_restarts_keeps_the_finished_ones(reference):
    def ctrl_c(k, run):
        if k == 1:
            raise KeyboardInterrupt

    r = solve(MODEL, **SMALL, on_restart=ctrl_c)
    assert r.interrupted and [run.restart for run in r.runs] == [0, 1]
    assert [run.value for run in r.runs] == [run.value for run in reference.runs[:2]]
    assert r.value == max(run.value for run in reference.runs[:2])


def test_interruption_during_the_final_evaluation_finishes_it(monkeypatch, reference):
    from decpomdp.inference.plan import EngineChoice

    real = EngineChoice.value  # the final evaluation's (EM's E-steps run on the engine itself)
    calls = []

    def evaluate_hit_by_ctrl_c(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(EngineChoice, "value", evaluate_hit_by_ctrl_c)
    r = solve(MODEL, **SMALL)
    assert r.interrupted and len(r.runs) == 1
    run = r.runs[0]
    # The run itself had ended: it says so, with its exact value.
    assert run.interrupted and run.stopped == "max_iter" and len(run.history) == 61
    assert run.value == reference.runs[0].value


def test_interruption_before_any_record_propagates(monkeypatch):
    import decpomdp.em.accelerate as accelerate_module

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(accelerate_module, "m_step", ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        solve(MODEL, **SMALL)


def test_checkpoints_are_written_when_due_and_refuse_other_settings(tmp_path):
    path = tmp_path / "ck.json"
    writer = Checkpointer(path, every=10)
    solve(MODEL, nodes=2, restarts=2, seed=0, max_iter=30, tol=-1, checkpoint=writer, accelerate="none", algorithm="em")
    # Per restart: after iterations 10, 20, 30 and at its end; then once more at the end.
    assert writer.writes == 2 * (3 + 1) + 1
    doc = json.loads(path.read_text())
    assert doc["format"] == "decpomdp-checkpoint/1" and doc["partial"] == []
    assert [len(f["records"]) for f in doc["finished"]] == [31, 31]
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was renamed

    with pytest.raises(CheckpointError, match="nodes 2 \\(now 3\\)"):
        solve(MODEL, nodes=3, restarts=2, seed=0, max_iter=30, tol=-1, resume=path, accelerate="none", algorithm="em")
    with pytest.raises(CheckpointError, match="another model"):
        solve(dp.models.broadcast_channel(), nodes=2, restarts=2, seed=0, max_iter=30, tol=-1, resume=path,
              accelerate="none", algorithm="em")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "decpomdp-checkpoint/1", "settings": {}}')
    with pytest.raises(CheckpointError, match="malformed"):
        load_checkpoint(bad)
    # A model signature or meta that is not an object (found by tests/test_fuzz_solve.py).
    for key, what in (("model", "NoneType"), ("meta", "list")):
        doc[key] = None if key == "model" else []
        bad.write_text(json.dumps(doc))
        with pytest.raises(CheckpointError, match=f'bad.json: malformed checkpoint \\("{key}" is {what}, not an object'):
            load_checkpoint(bad)
        doc = json.loads(path.read_text())


def test_restart_k_starts_from_the_kth_seed_child_whatever_the_number_of_restarts():
    a = start_policy(MODEL, 2, seed=3, k=2, restarts=4)
    b = start_policy(MODEL, 2, seed=3, k=2, restarts=100)
    assert_same_policy(a, b)


# -- parallel restarts ---------------------------------------------------------------
@pytest.mark.slow
def test_local_processes_give_the_sequential_result(reference):
    seen = []
    r = solve(MODEL, **SMALL, workers=2, callback=lambda k, rec, pol: seen.append((k, rec.iteration, pol)))
    assert_same_policy(r.policy, reference.policy)
    assert [run.value for run in r.runs] == [run.value for run in reference.runs]
    # Every record reached the caller, in order within each restart, without policies.
    for k in range(4):
        assert [i for kk, i, _ in seen if kk == k] == list(range(61))
    assert all(pol is None for _, _, pol in seen)


@pytest.mark.slow
def test_interrupted_parallel_solve_resumes_to_the_sequential_result(tmp_path):
    # Long runs, so that the interruption surely lands before any restart ends
    # (records reach the caller in batches; 60-iteration runs could all finish first).
    long = dict(SMALL, max_iter=1500)
    reference = solve(MODEL, **long)
    path = tmp_path / "ck.json"
    hits = []

    def ctrl_c_after_some_progress(k, record, policy):
        hits.append(k)
        if len(hits) == 30:
            raise KeyboardInterrupt

    first = solve(MODEL, **long, workers=2, callback=ctrl_c_after_some_progress, checkpoint=path)
    assert first.interrupted and first.runs
    for run in first.runs:
        # The exact value of each run's best policy is its best E-step's (Theorem 1) value.
        assert run.value == pytest.approx(max(h.value for h in run.history), rel=1e-10)
    ck = load_checkpoint(path)
    assert len(ck.finished) + len(ck.partial) >= 1 and not ck.complete
    again = resume(MODEL, path)
    assert_same_policy(again.policy, reference.policy)
    assert [run.value for run in again.runs] == [run.value for run in reference.runs]


@pytest.mark.slow
def test_eight_restarts_on_a_dask_local_cluster_give_the_sequential_result():
    distributed = pytest.importorskip("distributed", reason="dask[distributed] is not installed "
                                                            "(pip install 'decpomdp[distributed]')")
    settings = dict(nodes=2, restarts=8, seed=1, max_iter=25, tol=-1.0, accelerate="none", algorithm="em")
    sequential = solve(MODEL, **settings)
    seen = []
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        r = solve(MODEL, **settings, scheduler=client, callback=lambda k, rec, pol: seen.append((k, rec.iteration)))
    assert_same_policy(r.policy, sequential.policy)
    assert [run.value for run in r.runs] == [run.value for run in sequential.runs]
    assert [run.restart for run in r.runs] == list(range(8))
    for k in range(8):
        assert [i for kk, i in seen if kk == k] == list(range(26))


# -- pictures ------------------------------------------------------------------------
def assert_picture(path, width, height):
    image = pytest.importorskip("matplotlib.image")
    pixels = image.imread(str(path))
    assert pixels.shape[:2] == (height, width)
    rgb = pixels[..., :3]
    non_white = np.mean(np.any(rgb < 0.95, axis=-1))
    assert 0.01 < non_white < 0.9 and rgb.std() > 0.05


def test_result_plot_draws_a_line_per_restart(tmp_path, reference):
    pytest.importorskip("matplotlib")
    from decpomdp.plot import plot_result

    fig = plot_result(reference, tmp_path / "r.png", size=(800, 500))
    assert_picture(tmp_path / "r.png", 800, 500)
    value_axes = fig.axes[0]
    runs = [line for line in value_axes.lines if line.get_label().startswith("restart ")]
    assert len(runs) == 4
    best = [line for line in runs if line.get_linewidth() > 2]
    assert len(best) == 1 and best[0].get_ydata()[-1] == reference.history[-1].value
    # The legend names each restart's planner and phases.
    assert [line.get_label() for line in runs] == [
        f"restart {r.restart}: {r.planner}, {' > '.join(dict.fromkeys(h.phase for h in r.history))}"
        + (" (best)" if r is reference.best else "") for r in reference.runs]
    # Every panel draws every run's history: value and likelihood against iteration and against the
    # restart's own seconds (from its first record).
    for ax, (x, y) in zip(fig.axes, [("iteration", "value"), ("seconds", "value"), ("iteration", "likelihood"),
                                     ("seconds", "likelihood")]):
        assert ax.get_xlabel() == ("iteration" if x == "iteration" else "seconds since the restart's first record")
        lines = [line for line in ax.lines if line.get_linestyle() != "None"]
        assert len(lines) == len(reference.runs)
        for line, run in zip(lines, reference.runs):
            xs = [h.iteration if x == "iteration" else h.seconds - run.history[0].seconds for h in run.history]
            assert list(line.get_xdata()) == pytest.approx(xs, abs=1e-12)
            assert list(line.get_ydata()) == [getattr(h, y) for h in run.history]


def test_result_plot_marks_where_a_restart_changes_phase(tmp_path):
    pytest.importorskip("matplotlib")
    from decpomdp.plot import plot_result

    result = solve(dp.models.dectiger(), nodes=2, restarts=2, seed=0, max_iter=30)
    periodic = result.runs[1]
    assert periodic.planner == "periodic" and [h.phase for h in periodic.history][:2] == ["mbdp", "em"]
    fig = plot_result(result)
    markers = [line for line in fig.axes[0].lines if line.get_linestyle() == "None"]
    # EM's first record after the MBDP search is marked where it is: iteration 1, its value.
    em = [m for m in markers if m.get_marker() == "v" and list(m.get_xdata()) == [1]]
    assert em and list(em[0].get_ydata()) == [periodic.history[1].value]
    legend = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert "em begins" in legend


@pytest.mark.slow
def test_dbn_and_controller_pictures_and_dot(tmp_path, reference):
    pytest.importorskip("matplotlib")
    from decpomdp.draw import dbn_dot, dbn_graph, draw_dbn, draw_policy, policy_dot

    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch, Polygon

    fig = draw_dbn(MODEL, tmp_path / "dbn.png", size=(900, 600))
    assert_picture(tmp_path / "dbn.png", 900, 600)
    # What is drawn: a labelled node per variable (actions as square boxes, the reward a diamond),
    # an arrow per edge, a header per column.
    (ax,) = fig.axes
    graph = dbn_graph(MODEL)
    labels = {t.get_text() for t in ax.texts}
    assert set(graph.nodes) | {"t: state", "t: actions", "t + 1: state", "t + 1: observations"} == labels
    arrows = [p for p in ax.patches if isinstance(p, FancyArrowPatch)]
    assert len(arrows) == graph.number_of_edges() == 12
    boxes = [p for p in ax.patches if isinstance(p, FancyBboxPatch)]
    assert sorted(p.get_boxstyle().__class__.__name__ for p in boxes) == ["Round"] * 4 + ["Square"] * 2
    assert sum(isinstance(p, Polygon) for p in ax.patches) == 1

    fig = draw_policy(reference.policy, tmp_path / "fsc.png", model=MODEL)
    width, height = (fig.get_size_inches() * fig.dpi).round().astype(int)
    assert_picture(tmp_path / "fsc.png", width, height)
    # Per agent: a box per node (thick where nu >= 0.5), an arrow per successor reached with
    # probability >= 0.01, labelled with the observations leading there (a probability below 1
    # printed beside its observation).
    assert len(fig.axes) == 2
    obs = MODEL.agents[0].observation.labels
    for ax, c in zip(fig.axes, reference.policy.controllers):
        nodes = [p for p in ax.patches if isinstance(p, FancyBboxPatch)]
        assert [p.get_linewidth() > 2 for p in nodes] == [bool(x >= 0.5) for x in c.nu]
        arrows = [p for p in ax.patches if isinstance(p, FancyArrowPatch)]
        pairs = {(n, m) for n, o, m in zip(*np.nonzero(c.lam >= 0.01))}
        assert len(arrows) == len(pairs)
        texts = " ".join(t.get_text().replace("\n", " ") for t in ax.texts)
        for n, o, m in zip(*np.nonzero(c.lam >= 0.01)):
            p = c.lam[n, o, m]
            shown = obs[o] if f"{p:.2g}" == "1" else f"{obs[o]} {p:.2g}"
            assert shown in texts or (f"{p:.2g}" == "1" and "any" in texts)

    text = dbn_dot(MODEL)
    edges = {(u, v) for u, v in dbn_graph(MODEL).edges()}
    # s, a1, a2 into s' and into R; s', a1, a2 into each of o1' and o2'.
    assert text.count(" -> ") == len(edges) == 12
    assert '"s" -> "s\'"' in text and '"a1" [shape=box]' in text
    dot = policy_dot(reference.policy, MODEL, threshold=0.05)
    kept = sum(len({(n, m) for n, _, m in zip(*np.nonzero(c.lam >= 0.05))}) for c in reference.policy.controllers)
    assert dot.count(" -> ") == kept and "hear-left" in dot


# -- the sparse path's anchor (incomplete-LU preconditioning) --------------------------
def test_resume_on_the_sparse_path_keeps_the_anchor_and_the_trajectory(problems, tmp_path):
    """Box pushing takes the sparse path, whose solves are preconditioned by the
    ILU of an earlier policy (the run's anchor) and start from the last
    E-step's solutions.  Cut at iteration 37 and resumed from the checkpoint
    file, the run is bitwise the uninterrupted one."""
    from decpomdp.inference.engines.sparse import ANCHOR_EVERY

    model = dp.load(problems / "boxPushingUAI07.dpomdp", discount=0.9)
    assert dp.plan(model, dp.random_policy(model, 2, seed=0)).name == "sparse"
    settings = dict(nodes=2, restarts=1, seed=5, max_iter=60, tol=-1.0, accelerate="none", algorithm="em")
    full = solve(model, **settings)
    path = tmp_path / "ck.json"
    first = solve(model, **settings, callback=CtrlC(0, 37), checkpoint=path, checkpoint_every=10)
    assert first.interrupted
    state = load_checkpoint(path).partial[0]
    saved = state.engine_state
    assert state.iteration == 38 and saved["engine"] == "sparse" and saved["age"] == 38
    assert 1 <= saved["since"] <= ANCHOR_EVERY and saved["guess"] is not None
    # The anchor is the policy entering iteration age - since (bit for bit), not the current one.
    assert not np.array_equal(saved["anchor"][0]["pi"], state.policy.controllers[0].pi)
    seen = []
    run_em(model, start_policy(model, 2, seed=5, k=0, restarts=1), max_iter=60, tol=-1, accelerate="none",
           callback=lambda record, policy: seen.append(policy) or record.iteration == 38)
    for agent, c in zip(saved["anchor"], seen[38 - saved["since"]].controllers):
        for name in ("nu", "pi", "lam"):
            assert np.array_equal(np.asarray(agent[name]), c.tables[name].data), name
    again = resume(model, path)
    assert [r.likelihood for r in again.runs[0].history] == [r.likelihood for r in full.runs[0].history]
    assert_same_policy(again.policy, full.policy)


def test_an_anchor_changes_the_rounding_not_the_e_step(problems):
    from decpomdp.inference.engines.sparse import AnchorState

    model = dp.load(problems / "Mars.dpomdp", discount=0.9)
    old = dp.random_policy(model, 2, seed=1)
    now = dp.em.em_iteration(model, dp.em.em_iteration(model, old)[0])[0]
    engine = dp.plan(model, now).engine
    assert engine.name == "sparse"
    anchor = AnchorState(engine.moore_tables(old), age=1, gamma=0.9)  # not due for a refresh: old's ILU
    plain = dp.e_step(model, now)
    anchored = engine.e_step(now, dp.inference.reward_scale(model), anchor)
    assert anchored.state.anchor is anchor.anchor and anchored.state.age == 2
    assert anchored.likelihood == pytest.approx(plain.likelihood, rel=1e-13)
    for mine, theirs in zip(anchored.counts, plain.counts):
        for name, value in theirs.items():
            np.testing.assert_allclose(mine[name], value, rtol=0, atol=1e-9 * np.abs(value).max())


@pytest.mark.slow
def test_workers_give_the_sequential_policy_bit_for_bit_on_box_pushing(problems):
    """Restarts in spawned processes get pickled models; a table's memory layout
    decides the summation order, so factors are kept in C order (a transposed
    table from the file had given the 14th digit away)."""
    model = dp.load(problems / "boxPushingUAI07.dpomdp", discount=0.9)
    for accelerate in ("none", "squarem"):
        fields = dict(nodes=2, restarts=2, seed=0, max_iter=60, tol=-1.0, accelerate=accelerate, algorithm="em")
        here, there = solve(model, **fields), solve(model, **fields, workers=2)
        for a, b in zip(here.runs, there.runs):
            assert [h.likelihood for h in a.history] == [h.likelihood for h in b.history]
            assert a.value == b.value
        assert_same_policy(here.policy, there.policy)
