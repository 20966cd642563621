"""Build the API reference (HTML, pdoc) from the docstrings: `make docs` -> out/api/index.html.

Every module of the package is listed, not just the names `flexsym.__all__` re-exports, so each stage's
module (flexsym.bench.experiment, flexsym.bench.plant, ...) gets its page; the command line (flexsym.cli) is left out.
"""

from __future__ import annotations

import pkgutil
import sys
from pathlib import Path

import pdoc

import flexsym


def modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(flexsym.__path__, "flexsym.")]
    return ["flexsym", *sorted(n for n in names if not n.startswith("flexsym.cli"))]


def main(out: str = "out/api") -> Path:
    folder = Path(out)
    pdoc.render.configure(docformat="restructuredtext", footer_text=f"flexsym {flexsym.__version__}")
    pdoc.pdoc(*modules(), output_directory=folder)
    return folder / "index.html"


if __name__ == "__main__":
    print(main(*sys.argv[1:]))
