"""Deterministic improvement: greedy node updates accepted only when the exact value rises.

EM's multiplicative updates stop at local optima (most Dec-Tiger restarts at
always-listen) and cannot move a parameter that reached zero.  Against the
other agents' controllers, the E-step's messages say what every action and
successor of an agent's node is worth one step on
(:mod:`decpomdp.inference.gains`); choosing, per node, the best action and
the best successor per observation is a policy-improvement step (Pajarinen &
Peltonen's update for periodic controllers, a greedy M-step).  Here each
candidate -- first a whole agent's nodes at once, then node by node -- is
kept only if the exact value ``V(b0)`` rises, so a sweep never lowers it.

* :func:`round_policy`: every distribution to its most likely entry;
* :meth:`Improver.sweep`: rounds of greedy updates over every agent's nodes until none helps;
* :meth:`~decpomdp.planners.Grower.grow`: one more node for an agent, kept where the value rises;
* :func:`improve_run` and :func:`grow_run`: a planner's run continued by
  rounding and sweeps, or by growth, every accepted change a record.

They apply to Moore FSC controllers (:class:`~decpomdp.controllers.FSC`,
periodic ones included, whose layers ``allowed`` keeps); other controller
structures are left as they are.
"""

from __future__ import annotations

import numpy as np

from ..controllers import FSC, JointPolicy
from ..inference import reward_scale
from ..inference.gains import GainsError
from ..inference.plan import EngineChoice
from ..runs import Clock, Record, RunResult, StopReason

#: A change is kept when it raises the exact value by more than this (relative).
GAIN_TOL = 1e-10


def round_policy(policy: JointPolicy) -> JointPolicy:
    """Each FSC's distributions rounded to their most likely entry (ties to the first);
    other controllers are kept.

    Examples
    --------
    >>> import decpomdp as dp
    >>> p = round_policy(dp.random_policy(dp.models.dectiger(), 2, seed=0))
    >>> sorted({float(x) for c in p.controllers for x in c.pi.ravel()})
    [0.0, 1.0]
    """
    def one_hot(table):
        out = np.zeros_like(table)
        np.put_along_axis(out, table.argmax(axis=-1)[..., None], 1.0, axis=-1)
        return out

    replacements = {}
    for c, _ in policy.distinct():
        if isinstance(c, FSC):
            replacements[id(c)] = c.with_normalised_tables({"nu": one_hot(c.nu), "pi": one_hot(c.pi),
                                                            "lam": one_hot(c.lam)})
    return policy.replace(replacements)


def _deterministic(controller: FSC, nodes, actions, successors, start=None) -> FSC:
    """``controller`` with ``nodes`` made deterministic: ``actions[q]`` and ``successors[q, o]``."""
    pi, lam = np.array(controller.pi), np.array(controller.lam)
    for q in nodes:
        pi[q] = 0.0
        pi[q, actions[q]] = 1.0
        lam[q] = 0.0
        lam[q, np.arange(lam.shape[1]), successors[q]] = 1.0
    tables = {"pi": pi, "lam": lam}
    if start is not None:
        nu = np.zeros_like(controller.nu)
        nu[start] = 1.0
        tables["nu"] = nu
    return controller.with_normalised_tables(tables)


class Improver:
    """Sweeps of a model at a discount with one engine (see the module notes).

    Parameters
    ----------
    model : DecPOMDP
    discount : float, optional
    engines : EngineChoice or str
        The engine of every gain and value (a method name: its default clusters).
    allowed : callable, optional
        ``allowed(agent, controller)`` -> (Q, Q) bool array of the successors
        each node may move to (None: any).
    clock : Clock, optional
        Past its deadline no further candidate is tried.
    """

    def __init__(self, model, discount=None, engines="auto", allowed=None, clock: Clock | None = None):
        self.model, self.discount, self.allowed = model, discount, allowed
        self.engines = engines if isinstance(engines, EngineChoice) else EngineChoice(engines)
        self.scale = reward_scale(model, discount)
        self.evaluations = 0
        self.clock = clock

    def late(self) -> bool:
        return self.clock is not None and self.clock.late()

    def value(self, policy) -> float:
        self.evaluations += 1
        return self.engines.value(self.model, policy, self.discount)

    def candidates(self, policy, agent: int):
        """The agent's greedy choices against ``policy``: ``(actions, successors, start)``, or None."""
        c = policy.controllers[agent]
        if not isinstance(c, FSC):
            return None
        try:
            gains = self.engines.plan(self.model, policy).engine.node_gains(policy, self.scale, agent)
        except (GainsError, NotImplementedError):
            return None
        allowed = None if self.allowed is None else self.allowed(agent, c)
        actions, successors, _ = gains.best(allowed)
        return actions, successors, int(np.argmax(gains.start))

    def improve_agent(self, policy, agent: int, value: float) -> tuple:
        """One greedy pass over ``agent``'s nodes: ``(policy, value, changed)``."""
        found = self.candidates(policy, agent)
        if found is None:
            return policy, value, False
        actions, successors, start = found
        c = policy.controllers[agent]
        tied = [i for i, other in enumerate(policy.controllers) if other is c]
        nodes = list(range(c.size))
        # The whole agent at once (with its start node), then node by node.
        trials = [(nodes, start)] + [([q], None) for q in nodes] + [([], start)]
        changed = False
        for chosen, first in trials:
            if self.late():
                break
            new = _deterministic(c, chosen, actions, successors, first)
            if _same(new, c):
                continue
            candidate = policy.replace({id(c): new})
            v = self.value(candidate)
            if v > value + GAIN_TOL * max(1.0, abs(value)):
                policy, value, changed = candidate, v, True
                c = new
                if len(tied) > 1 or chosen == nodes:
                    break  # the gains were for the old policy: recompute them
        return policy, value, changed

    def sweep(self, policy, value=None, max_rounds: int = 50, callback=None) -> tuple:
        """Rounds over every agent until no greedy update raises the value: ``(policy, value, rounds)``.

        ``callback(policy, value)`` after every accepted change; returning True stops.
        """
        value = self.value(policy) if value is None else value
        for rounds in range(1, max_rounds + 1):
            any_change = False
            for agent in range(self.model.n_agents):
                policy, value, changed = self.improve_agent(policy, agent, value)
                any_change |= changed
                if changed and callback is not None and callback(policy, value):
                    return policy, value, rounds
            if not any_change or self.late():
                return policy, value, rounds
        return policy, value, max_rounds


def _same(a: FSC, b: FSC) -> bool:
    return all(np.array_equal(a.tables[n].data, b.tables[n].data) for n in ("nu", "pi", "lam"))


def grown(controller: FSC, source: int, observation: int) -> FSC:
    """``controller`` with one more node: a copy of the node that ``source``
    most likely moves to on ``observation``, which that edge now enters
    instead of it (with the same probability): the value is unchanged until
    the new node is changed.

    Examples
    --------
    >>> c = FSC.deterministic([0, 1], [[1, 0], [0, 1]], n_actions=3)
    >>> g = grown(c, 0, 0)
    >>> g.size, g.lam[0, 0].tolist(), g.pi[2].tolist()
    (3, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0])
    """
    Q = controller.size
    target = int(np.argmax(controller.lam[source, observation]))
    nu = np.append(controller.nu, 0.0)
    pi = np.vstack([controller.pi, controller.pi[target]])
    lam = np.zeros((Q + 1, controller.lam.shape[1], Q + 1))
    lam[:Q, :, :Q] = controller.lam
    lam[Q, :, :Q] = controller.lam[target]
    lam[source, observation, Q] = lam[source, observation, target]
    lam[source, observation, target] = 0.0
    return FSC(nu, pi, lam)


class Grower(Improver):
    """:class:`Improver` that also adds nodes (see :meth:`Grower.grow`)."""

    def grow(self, policy, value: float, agent: int, max_nodes: int, tries: int = 8) -> tuple:
        """Try adding one node to ``agent``'s FSC: ``(policy, value, grown)``.

        Each try copies the node entered by one of the most used edges into a
        new node that edge enters alone, gives the new node its greedy action
        and successors, and is kept if the exact value rises (the best try
        wins).  Edges are ranked by their expected counts.
        """
        c = policy.controllers[agent]
        if not isinstance(c, FSC) or c.size >= max_nodes:
            return policy, value, False
        if any(other is c for i, other in enumerate(policy.controllers) if i != agent):
            return policy, value, False  # tied controllers grow together: not here
        counts = self.engines.plan(self.model, policy).engine.e_step(policy, self.scale).counts[agent]
        usage = counts["lam"].sum(axis=2)  # (Q, O): how much each edge is used
        order = np.argsort(-usage, axis=None, kind="stable")[:tries]
        best = (policy, value)
        for flat in order:
            source, observation = np.unravel_index(flat, usage.shape)
            bigger = policy.replace({id(c): grown(c, int(source), int(observation))})
            found = self.candidates(bigger, agent)
            if found is None:
                continue
            actions, successors, _ = found
            new = _deterministic(bigger.controllers[agent], [c.size], actions, successors)
            candidate = bigger.replace({id(bigger.controllers[agent]): new})
            v = self.value(candidate)
            if v > best[1] + GAIN_TOL * max(1.0, abs(best[1])):
                best = (candidate, v)
        return best[0], best[1], best[0] is not policy


def _counts(run: RunResult) -> tuple:
    """E- and M-steps a run has done (its last record's, or its state's)."""
    if run.state is not None:
        return run.e_steps, run.history[-1].m_steps if run.history else 0
    last = run.history[-1] if run.history else None
    return (last.e_steps, last.m_steps) if last else (0, 0)


class _Recorder:
    """Appends a record of every accepted change to a copy of a run's history and reports it;
    the E-steps count the evaluations the improver made since the last record."""

    def __init__(self, context, history, e_steps: int, m_steps: int, improver: Improver):
        self.context, self.improver = context, improver
        self.history = list(history)
        self.e_steps, self.m_steps = e_steps, m_steps
        self.scale = reward_scale(context.model, context.discount)

    def __call__(self, policy, value: float, phase: str) -> None:
        self.e_steps += self.improver.evaluations
        self.improver.evaluations = 0
        r = Record(len(self.history), self.scale.likelihood(value), value, self.context.clock.seconds(),
                   self.e_steps, self.m_steps, phase)
        self.history.append(r)
        self.context.report(r, policy)


def improve_run(context, run: RunResult, grow: int = 0) -> RunResult:
    """``run`` continued by rounding (phase ``"polish"``) and improvement sweeps (``"sweep"``),
    then, where ``grow > 0`` and the sweeps stall, rounds of growth (``"grow"``: each Moore FSC up
    to ``grow`` nodes more, a node kept only where the value rises) with sweeps after each; every
    accepted change a record reported through ``context``; never worse than ``run``.

    Examples
    --------
    >>> import numpy as np, decpomdp as dp
    >>> from decpomdp.em import run_em
    >>> from decpomdp.planners import Context
    >>> m = dp.models.dectiger(); s = dp.Settings(nodes=2, max_iter=30)
    >>> ctx = Context(m, s, 0, np.random.SeedSequence(0))
    >>> r = improve_run(ctx, run_em(m, dp.random_policy(m, 2, seed=1), s))
    >>> r.value >= r.history[0].value, {h.phase for h in r.history} <= {"em", "polish", "sweep"}
    (True, True)
    """
    improver = Grower(context.model, context.discount, context.engines, clock=context.clock)
    record = _Recorder(context, run.history, *_counts(run), improver)

    policy, value = polished(run, improver, record)
    late = [False]

    def on_change(p, v):
        record(p, v, "sweep")
        late[0] = context.late()
        return late[0]

    def sweep(p, v):
        return improver.sweep(p, v, callback=on_change)[:2]

    if not context.late():
        policy, value = sweep(policy, value)
        late[0] = late[0] or context.late()
    if grow and not late[0]:
        policy, value = growth_rounds(improver, policy, value, [c.size + grow for c in policy.controllers], record,
                                      sweep)
        late[0] = context.late()
    return continued(context, run, policy, record, late[0])


def polished(run: RunResult, improver: Improver, record) -> tuple:
    """``run``'s policy rounded (:func:`round_policy`) where that raises the value, recorded as
    ``"polish"``: ``(policy, value)``."""
    policy, value = run.policy, run.value
    rounded = round_policy(policy)
    v = improver.value(rounded)
    if v > value + GAIN_TOL * max(1.0, abs(value)):
        policy, value = rounded, v
        record(policy, value, "polish")
    return policy, value


def continued(context, run: RunResult, policy, record, late: bool) -> RunResult:
    """``run`` continued to ``policy`` (``run`` itself where the policy is its own): the reported
    value, the recorder's history, and the time limit as the stop reason where ``late``."""
    if policy is run.policy:
        return run
    exact = context.reported_value(policy)
    return RunResult(policy=policy, value=exact, likelihood=record.scale.likelihood(exact), history=record.history,
                     converged=run.converged, stopped=StopReason.TIME_LIMIT if late else run.stopped,
                     seed=run.seed, state=run.state, restart=run.restart, planner=run.planner)


def growth_rounds(grower: Grower, policy, value: float, caps, record, improve) -> tuple:
    """Rounds of growth until none adds a node or the clock is late: each agent's FSC gets the node
    :meth:`Grower.grow` proposes, up to ``caps[agent]`` nodes (each accepted growth recorded as
    ``record(policy, value, "grow")``), then ``improve(policy, value) -> (policy, value)`` runs
    (sweeps, best responses).  Returns ``(policy, value)``."""
    while not grower.late():
        grew = False
        for agent in range(grower.model.n_agents):
            policy, value, changed = grower.grow(policy, value, agent, caps[agent])
            if changed:
                grew = True
                record(policy, value, "grow")
            if grower.late():
                break
        if not grew:
            break
        policy, value = improve(policy, value)
    return policy, value


def grow_run(context, run: RunResult) -> RunResult:
    """``run`` continued by controller growth: while the value rises, each agent's Moore FSC gets
    the node :meth:`~decpomdp.planners.Grower.grow` proposes, up to ``Settings.nodes`` nodes, with sweeps after every
    round; each accepted change a record (phase ``"grow"`` or ``"sweep"``).  The sizes reached are
    the returned policy's; it cannot be continued (``state`` None).

    Examples
    --------
    >>> import numpy as np, decpomdp as dp
    >>> from decpomdp.planners import Context, best_open_loop
    >>> from decpomdp.runs import RunResult
    >>> m = dp.models.get("meeting"); ctx = Context(m, dp.Settings(nodes=3), 0, np.random.SeedSequence(0))
    >>> p, v = best_open_loop(m)
    >>> r = grow_run(ctx, RunResult(policy=p, value=v, likelihood=0.5))
    >>> round(v, 3), round(r.value, 3), [c.size for c in r.policy.controllers], r.history[0].phase
    (3.405, 6.36, [3, 3], 'grow')
    >>> abs(r.value - dp.evaluate(m, r.policy)) < 1e-9
    True
    """
    model, settings = context.model, context.settings
    grower = Grower(model, context.discount, context.engines, clock=context.clock)
    caps = [settings.nodes] * model.n_agents if isinstance(settings.nodes, int) else list(settings.nodes)
    last = run.history[-1] if run.history else None
    record = _Recorder(context, run.history, last.e_steps if last else 0, last.m_steps if last else 0, grower)
    history = record.history

    def sweep(p, v):
        return grower.sweep(p, v, callback=lambda p, v: record(p, v, "sweep"))[:2]

    policy, value = growth_rounds(grower, run.policy, run.value, caps, record, sweep)
    if len(history) == len(run.history):
        return run
    stopped = StopReason.TIME_LIMIT if grower.late() else StopReason.FINISHED
    return RunResult(policy=policy, value=value, likelihood=history[-1].likelihood, history=history,
                     stopped=stopped, seed=run.seed, restart=run.restart, planner=run.planner)
