"""The pipeline algorithm: restarts that take turns among starts EM cannot reach from random policies.

EM from random policies stops at local optima far below the best known
values (Dec-Tiger's always-listen, box pushing's 60 of 224).  The pipeline
(``Settings.algorithm == "pipeline"``) gives restart ``k`` one of the starts
of :data:`SCHEDULE` (:data:`SCHEDULE_MANY` above two agents), in turn (restart ``k`` takes ``SCHEDULE[k % len(SCHEDULE)]``,
its random draws from restart ``k``'s seed, so a restart's result depends
only on the settings and ``k``, wherever it runs):

* ``("periodic", M, dw)``: an MBDP start (:func:`decpomdp.em.mbdp.mbdp_search`)
  of ``M`` layers of ``W + dw`` nodes, ``W`` the largest of ``Settings.nodes``
  (less where ``width ** agents`` would pass :data:`MAX_JOINT_TREES`);
  where EM on the periodic controller is cheap (:data:`CHEAP` interface
  entries), EM from it smoothed by :data:`EPSILON` within the structure,
  then polish and sweeps (:func:`decpomdp.em.restarts.improve_run`); the
  better of the MBDP controller and that run is the restart's result;
* ``("mealy", N)``: EM from a random ``N``-node Mealy controller (recycling's
  best known 31.929 is a 1-node Mealy controller); where that is not cheap,
  the periodic start ``FALLBACK`` instead;
* ``("open-loop",)``: the best one-node policy (every joint action, up to
  :data:`OPEN_LOOP_ENUMERATION` of them; beyond, coordinate ascent by the
  sweeps), then sweeps, then controller growth up to ``Settings.nodes``
  nodes per agent, kept only where the exact value rises (:func:`grow_run`);
* ``("moore", 0)``: the ``improve`` algorithm's restart: EM from a random
  Moore FSC of ``Settings.nodes`` nodes, polish and sweeps.

An MBDP start that the flat joint tables cannot hold (``ResourceError``, too
many agents) is replaced by the ``moore`` restart.  The reported value is
always the exact one as :func:`decpomdp.evaluate` gives it: EM's final
evaluation, or, for an MBDP controller kept as it is, the search's periodic
evaluation (iterated to :data:`decpomdp.em.mbdp.EVALUATION_TOL`; checked
against ``evaluate`` by the tests) where the plan's engine is exact, else
``evaluate`` itself.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from ..controllers import FSC, JointPolicy, Mealy, periodic_from_choices, random_policy
from ..inference import evaluate, plan, reward_scale
from .improve import Grower, Improver
from .mbdp import mbdp_search
from .results import Record, RunResult, RunState
from .run import run_em

#: Restart k's start: SCHEDULE[k % len(SCHEDULE)] (see the module notes).  Measured (gamma 0.9):
#: 3 x 3 gives Dec-Tiger 13.45 after EM and polish, 5 x 3 box pushing 199.8, 3 x 5 Mars 24.4, a
#: 1-node Mealy controller recycling 31.929 (benchmarks/results/quality.md).
#: Restart 0 is the ``moore`` one, EM's restart 0 with its sweeps: a solve never ends below plain
#: EM's first restart, even with one restart (recycling with 2 nodes: periodic 3 x 2 alone gives 26.3,
#: EM 31.496).
SCHEDULE = (("moore", 0), ("periodic", 3, 0), ("mealy", 1), ("periodic", 5, 0), ("periodic", 3, 2),
            ("open-loop",), ("periodic", 4, 0), ("periodic", 3, 1))

#: Models of more than two agents: every other restart is the ``moore`` one.  MBDP's joint trees
#: (width ** agents) force narrow layers there and EM from random starts finds the sensor networks'
#: best values: at 60 s the schedule above gave the 5-agent 5P network 344.5 where EM reached 366.3.
#: Restart k's ``moore`` start is EM's restart k's, so those restarts never end below EM's.
SCHEDULE_MANY = (("moore", 0), ("periodic", 3, 0), ("moore", 0), ("open-loop",), ("moore", 0), ("mealy", 1),
                 ("moore", 0), ("periodic", 4, 0))

#: A Mealy start whose EM is not cheap is replaced by this periodic start.
FALLBACK = ("periodic", 4, 1)

#: EM (and the sweeps) run on a start whose joint interface, |S| x prod_i nodes_i (Moore view), is at
#: most this; above it an E-step of the exact engines takes seconds (box pushing with 15 nodes: 20 s).
CHEAP = 5000

#: Rounds of periodic point-based improvement of each MBDP start (the search keeps the best
#: controller it meets, so more rounds never lower it).  Mars rovers, 3 layers of 5 nodes, seed 0
#: (``mbdp_search(mars, 3, 5, seed=0, rounds=R)``): 23.92 for R = 2 (the search's default), 24.40
#: for R = 4, in about 21 s.
PERIODIC_ROUNDS = 4

#: The smoothing of an MBDP start for EM (a deterministic controller is a fixed point of EM).
EPSILON = 0.05

#: An MBDP start's width is cut to keep width ** agents at most this (joint trees per layer; the
#: 5-agent star sensor network takes over 100 s for width 3, 1 s for width 2).
MAX_JOINT_TREES = 100

#: The open-loop start enumerates every joint action up to this many.
OPEN_LOOP_ENUMERATION = 256


def width_of(nodes) -> int:
    """The base width ``W`` of the periodic starts: the largest of the controller sizes."""
    return int(nodes) if isinstance(nodes, int) else int(max(nodes))


def _interface(model, sizes) -> int:
    return int(model.n_states) * int(np.prod([int(s) for s in sizes]))


def _moore_sizes(policy: JointPolicy) -> list:
    return [c.size * (c.observations + 1) if isinstance(c, Mealy) else c.size for c in policy.controllers]


def start_kind(model, settings, k: int) -> tuple:
    """Restart ``k``'s start (an entry of :data:`SCHEDULE`, after the replacements that depend on
    the model's size only).

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.em import Settings
    >>> [start_kind(dp.models.dectiger(), Settings(), k)[0] for k in range(4)]
    ['moore', 'periodic', 'mealy', 'periodic']
    """
    schedule = SCHEDULE if model.n_agents <= 2 else SCHEDULE_MANY
    kind = schedule[k % len(schedule)]
    if kind[0] == "mealy":
        sizes = [kind[1] * (a.observation.size + 1) for a in model.agents]
        if _interface(model, sizes) > CHEAP:
            return FALLBACK
    return kind


def _record(history, value, likelihood, seconds, phase, e_steps=0, m_steps=0) -> Record:
    return Record(len(history), likelihood, value, seconds, e_steps, m_steps, phase)


def _renumbered(records, offset: int) -> list:
    return [Record(offset + i, r.likelihood, r.value, r.seconds, r.e_steps, r.m_steps, r.phase)
            for i, r in enumerate(records)]


def _mbdp_result(model, settings, search, history, start_time, k, callback) -> RunResult:
    """The MBDP controller as a run's result (value: see the module notes)."""
    policy = search.policy
    value = search.value
    if not plan(model, policy, settings.method, settings.clusters).exact:
        value = evaluate(model, policy, settings.discount)
    scale = reward_scale(model, settings.discount)
    rec = _record(history, value, scale.likelihood(value), time.perf_counter() - start_time, "mbdp")
    history.append(rec)
    if callback is not None:
        callback(rec, policy)
    state = RunState(len(history), None, history, policy, len(history) - 1, "mbdp")
    return RunResult(policy, value, rec.likelihood, history, False, "mbdp", (settings.seed, k), False, state, k)


def pipeline_restart(model, k: int, state, settings, start_time: float, callback=None, on_state=None,
                     deadline: float | None = None, *, child, improve_run, moore) -> RunResult:
    """Restart ``k`` of a pipeline solve (see the module notes); ``state`` continues its EM part.

    :func:`decpomdp.em.restarts.run_restart` calls it with ``child`` (restart ``k``'s
    ``SeedSequence``), its ``improve_run`` and ``moore(settings)``, the improve restart.

    Examples
    --------
    >>> import time, decpomdp as dp
    >>> from decpomdp.em import Settings
    >>> m = dp.models.dectiger(); s = Settings(algorithm="pipeline", max_iter=300)
    >>> from decpomdp.em.restarts import run_restart
    >>> r = run_restart(m, 1, None, s, time.perf_counter())
    >>> round(r.value, 2), abs(r.value - dp.evaluate(m, r.policy)) < 1e-9, r.history[0].phase
    (13.45, True, 'mbdp')
    """
    kind = start_kind(model, settings, k)
    rng = np.random.default_rng(child)
    seed = (settings.seed, k)
    improve = settings.replace(algorithm="improve")
    if kind[0] == "moore":
        return moore(improve)
    if kind[0] == "mealy":
        start = None
        if state is None:
            start = random_policy(model, kind[1], seed=rng, kind="mealy")
        return run_em(model, start, settings, callback=callback, state=state, on_state=on_state,
                      start_time=start_time, seed=seed, restart=k, deadline=deadline)
    if kind[0] == "open-loop":
        return _open_loop(model, k, improve, start_time, callback, deadline, improve_run)
    _, layers, extra = kind
    width = width_of(settings.nodes) + extra
    while width > 1 and width ** model.n_agents > MAX_JOINT_TREES:
        width -= 1
    try:
        search = mbdp_search(model, layers, width, seed=rng, discount=settings.discount, rounds=PERIODIC_ROUNDS,
                             deadline=deadline)
    except ValueError:  # the flat joint tables do not fit (ResourceError) or too many agents
        return moore(improve)
    history: list = []
    if _interface(model, _moore_sizes(search.policy)) > CHEAP or (
            deadline is not None and time.perf_counter() >= deadline):
        return _mbdp_result(model, settings, search, history, start_time, k, callback)
    scale = reward_scale(model, settings.discount)
    history.append(_record(history, search.value, scale.likelihood(search.value),
                           time.perf_counter() - start_time, "mbdp"))
    if callback is not None:
        callback(history[0], search.policy)
    start = None
    if state is None:
        start = JointPolicy([_smoothed(c, width) for c in search.policy.controllers])
    run = run_em(model, start, settings, callback=callback, state=state, on_state=on_state, start_time=start_time,
                 seed=seed, restart=k, deadline=deadline)
    if not run.interrupted and run.stopped != "time_limit":
        run = improve_run(model, run, improve, start_time, deadline, callback)
    history = history + _renumbered(run.history, 1)
    if run.value >= search.value or run.interrupted:
        return RunResult(run.policy, run.value, run.likelihood, history, run.converged, run.stopped, seed,
                         run.interrupted, run.state, k)
    return RunResult(search.policy, search.value, history[0].likelihood, history, run.converged, run.stopped, seed,
                     False, run.state, k)


def _smoothed(c: FSC, width: int) -> FSC:
    """A deterministic periodic FSC mixed with the uniform one within its structure (:data:`EPSILON`)."""
    layers = c.size // width
    acts = c.pi.argmax(axis=1).reshape(layers, width)
    succ = (c.lam.argmax(axis=2) % width).reshape(layers, width, -1)
    return periodic_from_choices(acts, succ, c.pi.shape[1], start=int(c.nu.argmax()), epsilon=EPSILON)


def open_loop(model, discount=None, method: str = "auto") -> tuple:
    """The best one-node (open-loop, each agent repeating one action) policy: ``(policy, value)``;
    every joint action up to :data:`OPEN_LOOP_ENUMERATION`, beyond that coordinate ascent.

    Examples
    --------
    >>> import decpomdp as dp
    >>> p, v = open_loop(dp.models.dectiger())
    >>> round(v, 6), [int(c.pi.argmax()) for c in p.controllers]  # always listen
    (-20.0, [0, 0])
    """
    actions = [a.action.size for a in model.agents]
    observations = [a.observation.size for a in model.agents]

    def policy_of(joint):
        return JointPolicy([FSC.deterministic([a], [[0] * o], n) for a, o, n in zip(joint, observations, actions)])

    if int(np.prod(actions)) <= OPEN_LOOP_ENUMERATION:
        best = None
        for joint in itertools.product(*(range(n) for n in actions)):
            p = policy_of(joint)
            v = evaluate(model, p, discount, method)
            if best is None or v > best[1]:
                best = (p, v)
        return best
    p = policy_of([0] * len(actions))
    policy, value, _ = Improver(model, discount, method).sweep(p)
    return policy, value


def grow_run(model, run: RunResult, settings, start_time: float, deadline=None, callback=None) -> RunResult:
    """``run`` continued by controller growth: while the exact value rises, each agent's Moore FSC
    gets the node :meth:`decpomdp.em.improve.Grower.grow` proposes (a copy of the node behind its
    most used edge, with its greedy action and successors), up to ``Settings.nodes`` nodes (the
    cap), with sweeps after every round; each accepted change is a record (phase ``"grow"`` or
    ``"sweep"``).  The sizes reached are the returned policy's.

    Examples
    --------
    >>> import time, decpomdp as dp
    >>> from decpomdp.em import Settings
    >>> m = dp.models.get("meeting"); s = Settings(nodes=3)
    >>> p, v = open_loop(m)
    >>> r = grow_run(m, _open_loop_result(m, 0, s, p, v, time.perf_counter()), s, time.perf_counter())
    >>> round(v, 3), round(r.value, 3), [c.size for c in r.policy.controllers], r.history[1].phase
    (3.405, 6.36, [3, 3], 'grow')
    >>> abs(r.value - dp.evaluate(m, r.policy)) < 1e-9
    True
    """
    scale = reward_scale(model, settings.discount)
    grower = Grower(model, settings.discount, settings.method)
    grower.deadline = deadline
    caps = [settings.nodes] * model.n_agents if isinstance(settings.nodes, int) else list(settings.nodes)
    history = list(run.history)
    e_steps = run.history[-1].e_steps if run.history else 0
    m_steps = run.history[-1].m_steps if run.history else 0

    def record(policy, value, phase):
        nonlocal e_steps
        e_steps += grower.evaluations
        grower.evaluations = 0
        r = Record(len(history), scale.likelihood(value), value, time.perf_counter() - start_time, e_steps, m_steps,
                   phase)
        history.append(r)
        if callback is not None:
            callback(r, policy)

    policy, value = run.policy, run.value
    while not grower.late():
        grew = False
        for agent in range(model.n_agents):
            policy, value, changed = grower.grow(policy, value, agent, caps[agent])
            if changed:
                grew = True
                record(policy, value, "grow")
            if grower.late():
                break
        if not grew:
            break
        policy, value, _ = grower.sweep(policy, value, callback=lambda p, v: record(p, v, "sweep"))
    if len(history) == len(run.history):
        return run
    stopped = "time_limit" if grower.late() else "grown"
    return RunResult(policy, value, history[-1].likelihood, history, False, stopped, run.seed, False,
                     RunState(len(history), None, history, policy, len(history) - 1, stopped), run.restart)


def _open_loop_result(model, k, settings, policy, value, start_time, callback=None) -> RunResult:
    scale = reward_scale(model, settings.discount)
    history = [_record([], value, scale.likelihood(value), time.perf_counter() - start_time, "open-loop")]
    if callback is not None:
        callback(history[0], policy)
    return RunResult(policy, value, history[0].likelihood, history, False, "open-loop", (settings.seed, k), False,
                     RunState(1, None, history, policy, 0, "open-loop"), k)


def _open_loop(model, k, settings, start_time, callback, deadline, improve_run) -> RunResult:
    """The open-loop restart: the best one-node policy, the sweeps, then growth up to
    ``Settings.nodes`` nodes (:func:`grow_run`)."""
    policy, value = open_loop(model, settings.discount, settings.method)
    run = _open_loop_result(model, k, settings, policy, value, start_time, callback)
    if deadline is not None and time.perf_counter() >= deadline:
        return run
    run = improve_run(model, run, settings, start_time, deadline, callback)
    if deadline is not None and time.perf_counter() >= deadline:
        return run
    return grow_run(model, run, settings, start_time, deadline, callback)
