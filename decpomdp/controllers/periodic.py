"""Periodic finite-state controllers (Pajarinen & Peltonen, NIPS 2011).

A periodic controller has ``layers`` layers of ``width`` nodes; node
``n = m * width + k`` is node ``k`` of layer ``m = n // width``, and a node of
layer ``m`` moves only to nodes of layer ``(m + 1) % layers``.  It is a plain
:class:`~decpomdp.controllers.FSC` whose ``lam`` is zero outside the next
layer and whose ``nu`` is zero outside layer 0.  EM's M-step multiplies every
entry by its expected count, and the count of a zero entry is zero, so these
*structural zeros* stay zero through plain and accelerated EM (SQUAREM's
projection cuts negative entries to 0 and renormalises, which keeps zeros
too): the generic EM, every engine and the policy file work unchanged.  A
``floor > 0`` (:func:`decpomdp.em.normalize_counts`) mixes in the uniform
distribution and so breaks the structure; :func:`check_periodic` tells.
"""

from __future__ import annotations

import numbers

import numpy as np

from .controller import PolicyError
from .fsc import FSC


def _positive(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise PolicyError(f"periodic controller: {name} must be an integer >= 1, got {value!r}")
    return int(value)


def layer_of(node: int, width: int) -> int:
    """The layer of ``node`` in a periodic controller whose layers have ``width`` nodes.

    Examples
    --------
    >>> [layer_of(n, 2) for n in range(6)]
    [0, 0, 1, 1, 2, 2]
    """
    width = _positive(width, "width")
    if isinstance(node, bool) or not isinstance(node, numbers.Integral) or node < 0:
        raise PolicyError(f"periodic controller: a node is an integer >= 0, got {node!r}")
    return int(node) // width


def periodic_mask(layers: int, width: int, observations: int) -> np.ndarray:
    """Where a periodic controller's ``lam[n][o][n']`` may be nonzero (a boolean array).

    Examples
    --------
    >>> periodic_mask(2, 1, 1)[:, 0, :].astype(int).tolist()
    [[0, 1], [1, 0]]
    """
    layers, width = _positive(layers, "layers"), _positive(width, "width")
    observations = _positive(observations, "observations")
    layer = np.arange(layers * width) // width
    allowed = layer[None, :] == (layer[:, None] + 1) % layers  # (n, n')
    return np.broadcast_to(allowed[:, None, :], (layers * width, observations, layers * width)).copy()


def periodic_fsc(layers: int, width: int, actions: int, observations: int, rng=None) -> FSC:
    """A periodic controller: uniform within the structure, or random rows.

    Parameters
    ----------
    layers, width : int
        ``layers`` layers (the period) of ``width`` nodes each; ``layers * width`` nodes.
    actions, observations : int
        The agent's numbers of actions and observations.
    rng : None, int or numpy.random.Generator
        ``None``: every distribution uniform over what the structure allows
        (``nu`` over layer 0, ``lam`` over the next layer).  Otherwise a seed or
        generator: entries uniform in [0, 1) within the structure, rows
        normalised (as :meth:`FSC.random`).

    Returns
    -------
    FSC

    Raises
    ------
    PolicyError
        For a size that is not an integer >= 1.

    Examples
    --------
    >>> c = periodic_fsc(3, 2, actions=3, observations=2)
    >>> c.size, c.nu.tolist(), c.lam[0, 0].tolist()
    (6, [0.5, 0.5, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5, 0.5, 0.0, 0.0])
    >>> c.lam[5, 1].tolist()  # the last layer moves to layer 0
    [0.5, 0.5, 0.0, 0.0, 0.0, 0.0]
    >>> check_periodic(periodic_fsc(3, 2, 3, 2, rng=0), width=2)
    3
    >>> periodic_fsc(0, 2, 3, 2)
    Traceback (most recent call last):
    ...
    decpomdp.controllers.controller.PolicyError: periodic controller: layers must be an integer >= 1, got 0
    """
    layers, width = _positive(layers, "layers"), _positive(width, "width")
    actions, observations = _positive(actions, "actions"), _positive(observations, "observations")
    nodes = layers * width
    mask = periodic_mask(layers, width, observations)
    first = np.arange(nodes) < width
    if rng is None:
        nu = first / width
        pi = np.full((nodes, actions), 1.0 / actions)
        lam = mask / width
    else:
        rng = np.random.default_rng(rng)

        def rows(shape, where):
            x = (rng.random(shape) + 1e-12) * where  # never an all-zero row
            return x / x.sum(axis=-1, keepdims=True)

        nu = rows(nodes, first)
        pi = rows((nodes, actions), np.ones((nodes, actions), dtype=bool))
        lam = rows((nodes, observations, nodes), mask)
    return FSC(nu, pi, lam)


def periodic_from_choices(actions, successors, n_actions: int, start: int = 0, epsilon: float = 0.0) -> FSC:
    """A periodic controller from an action and successors per node, layer by layer.

    Parameters
    ----------
    actions : array_like of int, shape (layers, width)
        ``actions[m][k]``: the action of node ``k`` of layer ``m``.
    successors : array_like of int, shape (layers, width, observations)
        ``successors[m][k][o]``: the node of layer ``(m + 1) % layers`` (its
        index within that layer, in ``[0, width)``) that node ``k`` of layer ``m``
        moves to on observation ``o``.
    n_actions : int
        The agent's number of actions.
    start : int
        The node of layer 0 the controller starts in.
    epsilon : float in [0, 1)
        Mix every distribution with the uniform one *within the structure*:
        ``(1 - epsilon) * choice + epsilon * uniform`` (0: deterministic).  A
        deterministic controller is a fixed point of EM (its zero entries have
        zero counts), so a start for EM wants ``epsilon > 0``.

    Returns
    -------
    FSC

    Examples
    --------
    Listen (action 0) twice, then open (action 2) whatever was heard:

    >>> c = periodic_from_choices([[0], [0], [2]], [[[0, 0]], [[0, 0]], [[0, 0]]], n_actions=3)
    >>> c.pi.argmax(axis=1).tolist(), c.lam[2, 0].tolist()
    ([0, 0, 2], [1.0, 0.0, 0.0])
    >>> periodic_from_choices([[0], [0]], [[[0, 0]], [[0, 0]]], 3, epsilon=0.3).lam[0, 0].tolist()
    [0.0, 1.0]
    """
    acts = np.asarray(actions)
    succ = np.asarray(successors)
    if acts.ndim != 2 or acts.size == 0 or not np.issubdtype(acts.dtype, np.integer):
        raise PolicyError(f"periodic controller: actions must be integers of shape (layers, width), got {acts.shape}")
    layers, width = acts.shape
    if succ.ndim != 3 or succ.shape[:2] != (layers, width) or succ.shape[2] < 1 or \
            not np.issubdtype(succ.dtype, np.integer):
        raise PolicyError(f"periodic controller: successors must be integers of shape ({layers}, {width}, "
                          f"observations), got {succ.shape}")
    n_actions = _positive(n_actions, "n_actions")
    if acts.min() < 0 or acts.max() >= n_actions:
        raise PolicyError(f"periodic controller: actions must lie in [0, {n_actions}), found {acts.min()}..{acts.max()}")
    if succ.min() < 0 or succ.max() >= width:
        raise PolicyError(f"periodic controller: successors index the next layer, in [0, {width}); "
                          f"found {succ.min()}..{succ.max()}")
    if isinstance(start, bool) or not isinstance(start, numbers.Integral) or not 0 <= start < width:
        raise PolicyError(f"periodic controller: start must be a node of layer 0, in [0, {width}), got {start!r}")
    if not (isinstance(epsilon, numbers.Real) and 0.0 <= float(epsilon) < 1.0):
        raise PolicyError(f"periodic controller: epsilon must be a number in [0, 1), got {epsilon!r}")
    eps = float(epsilon)
    observations = succ.shape[2]
    nodes = layers * width
    node = np.arange(nodes)
    layer = node // width
    nu = np.zeros(nodes)
    nu[:width] = eps / width
    nu[start] += 1.0 - eps
    pi = np.full((nodes, n_actions), eps / n_actions)
    pi[node, acts.reshape(-1)] += 1.0 - eps
    lam = periodic_mask(layers, width, observations) * (eps / width)
    target = ((layer + 1) % layers)[:, None] * width + succ.reshape(nodes, observations)  # (n, o) -> n'
    lam[node[:, None], np.arange(observations)[None, :], target] += 1.0 - eps
    return FSC(nu, pi, lam)


def check_periodic(fsc: FSC, width: int) -> int:
    """Check that ``fsc`` is periodic with layers of ``width`` nodes; return the number of layers.

    The structure holds when ``nu`` is zero outside layer 0 and ``lam[n][o][n']``
    is zero (exactly) wherever ``n'`` is not in the layer after ``n``'s.

    Raises
    ------
    PolicyError
        Naming the first entry that breaks the pattern, or a size that is not a
        multiple of ``width``.

    Examples
    --------
    >>> check_periodic(periodic_fsc(4, 2, 3, 2), width=2)
    4
    >>> check_periodic(FSC.uniform(2, 3, 2), width=1)
    Traceback (most recent call last):
    ...
    decpomdp.controllers.controller.PolicyError: not periodic with width 1: nu[1] = 0.5, but only layer 0 may start
    >>> check_periodic(FSC([1.0, 0.0], [[1.0], [1.0]], [[[0.5, 0.5]], [[1.0, 0.0]]]), width=1)
    Traceback (most recent call last):
    ...
    decpomdp.controllers.controller.PolicyError: not periodic with width 1: lam[0][0][0] = 0.5, but node 0 (layer 0) may only move to layer 1
    """
    width = _positive(width, "width")
    if not isinstance(fsc, FSC):
        raise PolicyError(f"check_periodic needs an FSC, got {type(fsc).__name__}")
    nodes = fsc.size
    if nodes % width:
        raise PolicyError(f"not periodic with width {width}: {nodes} nodes is not a multiple of {width}")
    layers = nodes // width
    outside = np.flatnonzero(fsc.nu[width:]) + width
    if outside.size:
        n = int(outside[0])
        raise PolicyError(f"not periodic with width {width}: nu[{n}] = {float(fsc.nu[n])!r}, but only layer 0 may start")
    bad = np.argwhere((fsc.lam != 0) & ~periodic_mask(layers, width, fsc.lam.shape[1]))
    if bad.size:
        n, o, m = (int(x) for x in bad[0])
        raise PolicyError(f"not periodic with width {width}: lam[{n}][{o}][{m}] = {float(fsc.lam[n, o, m])!r}, but node {n} "
                          f"(layer {n // width}) may only move to layer {(n // width + 1) % layers}")
    return layers


def periodic_width(c, threshold: float = 0.0):
    """The narrowest width with which ``c`` is periodic with two layers or more (only moves and
    starts of probability above ``threshold`` counted), or None where there is none.

    Examples
    --------
    >>> periodic_width(periodic_fsc(3, 2, actions=3, observations=2)), periodic_width(FSC.uniform(2, 3, 2))
    (2, None)
    """
    if not isinstance(c, FSC):
        return None
    drawn, starts = c.lam > threshold, c.nu > threshold
    for width in range(1, c.size // 2 + 1):
        if c.size % width or starts[width:].any():
            continue
        if not (drawn & ~periodic_mask(c.size // width, width, c.lam.shape[1])).any():
            return width
    return None
