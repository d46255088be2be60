"""Builds the API reference: HTML from the docstrings of seqslam_rs and every public
submodule (pdoc), into DIR (default ``build/api`` in the repository, git-ignored).

    python scripts/api_docs.py [DIR]

Exits non-zero on a module that does not import and on any pdoc warning (an annotation or
a reference it cannot resolve, an include it cannot read), so that CI fails on them.
"""

from __future__ import annotations

import pkgutil
import sys
import warnings
from pathlib import Path

import pdoc
import pdoc.render

import seqslam_rs


def public_modules() -> list[str]:
    """``seqslam_rs`` and its submodules whose names do not start with an underscore (the
    package's ``__all__`` names functions only, so pdoc would not list the submodules)."""
    subs = (m.name for m in pkgutil.iter_modules(seqslam_rs.__path__) if not m.name.startswith("_"))
    return ["seqslam_rs", *(f"seqslam_rs.{name}" for name in subs)]


def main(argv: list[str]) -> int:
    """Writes the reference to ``argv[0]`` (or ``build/api``); returns the exit code."""
    out = Path(argv[0]) if argv else Path(__file__).resolve().parents[1] / "build" / "api"
    warnings.simplefilter("error", UserWarning)  # pdoc reports every problem as a UserWarning
    # One docstring style in the package: Google ("Args:", "Returns:", "Raises:").
    pdoc.render.configure(docformat="google", footer_text=f"seqslam_rs {seqslam_rs.__version__}")
    modules = public_modules()
    pdoc.pdoc(*modules, output_directory=out)
    print(f"API reference of {len(modules)} modules: {out / 'index.html'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
