"""Sphinx configuration of flexsym's manual: `make docs` builds it into out/docs/ (index.html).

Sphinx with numpydoc and the pydata theme, the scientific-Python convention. The pages are MyST markdown;
the notebooks are read by myst-nb (no pandoc) and shown as committed, without outputs: they are not executed
by default, because the test suite already executes every one (tests/test_notebooks.py) and running them again
adds minutes to every build; FLEXSYM_DOCS_EXECUTE=1 runs them.
"""

from __future__ import annotations

import os
import re
import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))  # the checkout's flexsym, not another installed copy
sys.path.insert(0, str(DOCS))

import tables  # noqa: E402

import flexsym  # noqa: E402

project = "flexsym"
author = "the flexsym developers"
copyright = "the flexsym developers"
release = version = flexsym.__version__

# sphinx-mathjax-offline: the pages' equations render from a MathJax shipped with the site, with no network
extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.autosummary", "numpydoc", "sphinx.ext.mathjax",
              "sphinx-mathjax-offline"]
templates_path = ["_templates"]
# _generated/ holds tables that pages include; the command line (flexsym.cli) is argparse, documented by --help
exclude_patterns = ["_build", "_generated", "generated/flexsym.cli*", "**.ipynb_checkpoints"]
default_role = "literal"  # a `name` in a docstring is code, as in markdown

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 4  # the format pages link to their own sections (#effects)
# FLEXSYM_DOCS_EXECUTE=1 make docs runs the notebooks while building, to show their outputs and figures (minutes);
# the kernels import this checkout's flexsym. A failing cell then fails the build.
EXECUTE = os.environ.get("FLEXSYM_DOCS_EXECUTE", "") not in ("", "0")
nb_execution_mode = "force" if EXECUTE else "off"
nb_execution_timeout = 600
nb_execution_raise_on_error = True
if EXECUTE:
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))

autosummary_generate = True
# ignore-module-all: a package documents what it defines, not what its __all__ re-exports from its modules (each
# of those has its page; documenting it twice gives two targets for one name)
autodoc_default_options = {"member-order": "bysource", "ignore-module-all": True}
numpydoc_show_class_members = False  # autodoc lists the members; numpydoc's tables would list them twice
numpydoc_validation_checks: set[str] = set()

html_theme = "pydata_sphinx_theme"
html_title = f"flexsym {release}"
html_theme_options = {"navigation_with_keys": False, "show_toc_level": 2}
html_show_sourcelink = False

_CODE = re.compile(r"(``.*?``|`[^`]*`)")


def escape_bars(app, what, name, obj, options, lines: list[str]) -> None:
    """Docstrings write an absolute value as |x|, which reStructuredText reads as a substitution: escape the
    bars outside code spans and tables, so `help()` and the manual show the same text."""
    for i, line in enumerate(lines):
        bare = line.strip()
        if bare.startswith(("+-", "+=")) or (len(bare) > 1 and bare[0] == bare[-1] == "|"):
            continue  # a table's rule or row
        parts = _CODE.split(line)
        lines[i] = "".join(p if k % 2 else p.replace("|", r"\|") for k, p in enumerate(parts))


def copy_notebooks() -> None:
    """Sphinx reads only files under docs/: the notebooks are copied into docs/notebooks/ (not committed)."""
    target = DOCS / "notebooks"
    target.mkdir(exist_ok=True)
    sources = {p.name: p for p in (ROOT / "notebooks").glob("*.ipynb")}
    for old in target.glob("*.ipynb"):
        if old.name not in sources:
            old.unlink()
    for name, source in sources.items():
        copy = target / name
        if not copy.is_file() or copy.read_bytes() != source.read_bytes():
            shutil.copyfile(source, copy)


def setup(app):
    from pygments.lexers.special import TextLexer

    app.add_lexer("csv", TextLexer)  # the record format's examples are fenced as csv, which Pygments lacks
    app.connect("autodoc-process-docstring", escape_bars, priority=100)
    copy_notebooks()
    tables.write_all()
