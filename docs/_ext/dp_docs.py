"""Helpers for the decpomdp documentation build.

* :func:`library_figures`, a sphinx-gallery image scraper for the figures
  :mod:`decpomdp.plot` and :mod:`decpomdp.draw` return: they are drawn on an
  off-screen Agg canvas, never through pyplot, so the default matplotlib
  scraper does not see them.  Every such figure held in an example's
  variables (or in a list, tuple or dict there) after a code block is
  written once, in the order they appear.  It runs before sphinx-gallery's
  matplotlib scraper, so that pyplot's figures are told apart (they have a
  figure manager until that scraper closes them).
* The ``mathml`` math renderer: every ``:math:`` role and ``.. math::``
  block is turned into MathML while the site is built (``latex2mathml``,
  in the ``docs`` extra), so the equations read without any script and
  without internet; browsers render MathML natively.  A formula it cannot
  convert fails the build with the formula named.
* A ``missing-reference`` handler resolving the many names of one object:
  ``decpomdp.Factor`` is ``decpomdp.dbn.Factor`` is
  ``decpomdp.dbn.factors.Factor``.  A reference (or a signature's type hint)
  naming any of them resolves to the one the API reference documents; a
  name no documented object answers to still fails the nitpicky build.
"""

from __future__ import annotations

import importlib
import inspect
import re

from sphinx.util import logging

logger = logging.getLogger(__name__)

# -- the gallery scraper -------------------------------------------------------------
_SEEN: dict = {}


def _figures_in(value, depth=0):
    from matplotlib.figure import Figure

    if isinstance(value, Figure):
        yield value
    elif depth < 2 and isinstance(value, (list, tuple)):
        for v in value:
            yield from _figures_in(v, depth + 1)
    elif depth < 2 and isinstance(value, dict):
        for v in value.values():
            yield from _figures_in(v, depth + 1)


def library_figures(block, block_vars, gallery_conf, **kwargs):
    """Save the new off-screen figures an example block left in its variables."""
    from sphinx_gallery.scrapers import figure_rst

    seen = _SEEN.setdefault(block_vars["src_file"], [])
    names = []
    for name, value in list(block_vars["example_globals"].items()):
        if name.startswith("__"):
            continue
        for fig in _figures_in(value):
            if any(fig is s for s in seen):
                continue  # written already
            seen.append(fig)
            if fig.canvas.manager is not None:
                continue  # a pyplot figure: the matplotlib scraper's, which runs next
            path = next(block_vars["image_path_iterator"])
            fig.savefig(path, dpi=fig.dpi)
            names.append(path)
    return figure_rst(names, gallery_conf["src_dir"])


# -- one object, many names ------------------------------------------------------------
def _import(name: str):
    """The object ``name`` means in Python: attributes first (``decpomdp.inference.plan``
    is the function the package exports, not the module of the same name)."""
    parts = name.split(".")
    try:
        obj = importlib.import_module(parts[0])
    except Exception:
        return None
    for i, part in enumerate(parts[1:], start=2):
        if hasattr(obj, part):
            obj = getattr(obj, part)
            continue
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except Exception:
            return None
    return obj


def _source_module(node) -> str | None:
    """The module whose docstring holds ``node`` ("...: docstring of decpomdp.solver.solve.solve")."""
    source = node.source or ""
    if "docstring of " not in source:
        return None
    parts = source.split("docstring of ", 1)[1].split(".")
    for i in range(len(parts), 0, -1):
        if inspect.ismodule(_import(".".join(parts[:i]))):
            return ".".join(parts[:i])
    return None


def _key(obj):
    if inspect.ismodule(obj) or inspect.isclass(obj) or inspect.isroutine(obj):
        return id(obj)
    if isinstance(obj, property):
        return id(obj)
    return None


def _documented(env):
    table = getattr(env, "_dp_documented", None)
    if table is None:
        table = {}
        for name, entry in env.get_domain("py").objects.items():
            if getattr(entry, "aliased", False) or not name.startswith("decpomdp"):
                continue
            obj = _import(name)
            key = _key(obj) if obj is not None else None
            if key is not None:
                table.setdefault(key, (name, obj))
        env._dp_documented = table
    return table


def missing_reference(app, env, node, contnode):
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip("~.")
    if not target:
        return None
    candidates = [target]
    module, cls = node.get("py:module"), node.get("py:class")
    for context in (module, _source_module(node)):
        while context:
            if cls and context == module:
                candidates.append(f"{context}.{cls}.{target}")
            candidates.append(f"{context}.{target}")
            context = context.rpartition(".")[0]
    table = _documented(env)
    domain = env.get_domain("py")
    existing = None
    for cand in candidates:
        if not cand.startswith("decpomdp"):
            continue
        obj = _import(cand)
        if obj is None:
            continue
        existing = existing or cand
        key = _key(obj)
        if key is None or key not in table:
            continue
        found = domain.resolve_xref(env, node["refdoc"], app.builder, "obj", table[key][0], node, contnode)
        if found is not None:
            return found
    if existing is not None:
        # A real object of the package that the reference does not document (a private
        # helper, an attribute, a constant): plain code text, not a broken link.
        logger.debug("dp_docs: %s is %s, not documented: left as text", target, existing)
        return contnode
    return None


# -- math rendered at build time -----------------------------------------------------
_PRIMED = re.compile(r"<msup>(<mi>[^<]*</mi>)<mi>&#x02032;</mi></msup>")


def _mathml(latex: str, display: str, where) -> str:
    from latex2mathml.converter import convert

    try:
        out = convert(latex.strip(), display=display)
    except Exception as exc:  # the converter's own errors are plain exceptions
        raise ValueError(f"{where}: cannot render the formula {latex!r} as MathML: {exc}") from exc
    # X' is a prime after X (the glyph sits high already), not a prime raised as an exponent.
    return _PRIMED.sub(r'\1<mo lspace="0" rspace="0">&#x02032;</mo>', out)


def _where(node) -> str:
    return f"{node.source or '?'}:{node.line or '?'}"


def html_visit_math(self, node):
    self.body.append(self.starttag(node, "span", "", CLASS="math notranslate"))
    self.body.append(_mathml(node.astext(), "inline", _where(node)) + "</span>")
    from docutils import nodes

    raise nodes.SkipNode


def html_visit_displaymath(self, node):
    from docutils import nodes
    from sphinx.util.math import get_node_equation_number

    self.body.append(self.starttag(node, "div", CLASS="math notranslate"))
    if node["number"]:
        number = get_node_equation_number(self, node)
        self.body.append(f'<span class="eqno">({number})')
        self.add_permalink_ref(node, "Link to this equation")
        self.body.append("</span>")
    # Blank-line-separated equations are rendered one under the other.
    for part in (p for p in node.astext().split("\n\n") if p.strip()):
        self.body.append(_mathml(part, "block", _where(node)))
    self.body.append("</div>\n")
    raise nodes.SkipNode


def setup(app):
    app.connect("missing-reference", missing_reference)
    app.add_html_math_renderer("mathml", (html_visit_math, None), (html_visit_displaymath, None))
    return {"parallel_read_safe": True, "parallel_write_safe": True, "version": "1"}
