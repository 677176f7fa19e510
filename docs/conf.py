"""Sphinx configuration for the decpomdp documentation.

Build (from the repository root)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html
"""

import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "agg")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

import decpomdp  # noqa: E402

project = "decpomdp"
author = "the decpomdp authors"
copyright = "the decpomdp authors"
version = release = decpomdp.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "dp_docs",
]

# Equations as MathML, rendered while the site is built (dp_docs, latex2mathml): no script, no CDN.
html_math_renderer = "mathml"

templates_path = ["_templates"]
exclude_patterns = ["_build", "examples/README.rst", "sg_execution_times.rst", "**/*.ipynb"]
root_doc = "index"
default_role = "py:obj"

# -- cross-references: nitpicky inside the project ------------------------------------
nitpicky = True
# No internet at build time, so no intersphinx: these stay plain text.
nitpick_ignore_regex = [
    (r"py:.*", r"(numpy|np|scipy|networkx|nx|opt_einsum|matplotlib|dask|distributed|tqdm)(\..*)?"),
    (r"py:.*", r"(collections\.abc|typing|pathlib|os|argparse|concurrent\.futures|dataclasses|enum|random)\..*"),
    (r"py:.*", r"(Path|PathLike|Mapping|Sequence|Callable|Iterable|Iterator|Any|ArrayLike|Generator)"),
]

# -- autodoc / autosummary / numpydoc --------------------------------------------------
autosummary_generate = True
autosummary_imported_members = False
autodoc_typehints = "signature"
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True}
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks = set()

# -- sphinx-gallery ----------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "within_subsection_order": "FileNameSortKey",
    # pyplot figures, and the library's own off-screen (Agg) figures held in variables
    "image_scrapers": ("dp_docs.library_figures", "matplotlib"),
    "abort_on_example_error": True,
    "remove_config_comments": True,
    "min_reported_time": 0,
    "show_memory": False,
    "download_all_examples": False,
    "write_computation_times": False,
}

# -- HTML ------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"decpomdp {release}"
html_static_path = ["_static"]
html_css_files = ["decpomdp.css"]
html_show_sourcelink = False
html_theme_options = {
    "navbar_align": "left",
    "show_toc_level": 2,
    "navigation_with_keys": False,
    "secondary_sidebar_items": ["page-toc"],
}
html_sidebars = {"index": []}
