"""Build the API reference from the docstrings: ``python docs/build_api.py [OUT]`` (default
``docs/api``; extra ``dev`` has pdoc). Every public module of the package gets a page
(modules whose names start with ``_`` are internal, and ``coopmanip.peers`` runs other
simulators for the bench), with a search box; open
``OUT/index.html``."""

from __future__ import annotations

import os
import pkgutil
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # importing the render modules needs no display


def public_modules() -> list[str]:
    import coopmanip

    names = ["coopmanip"]
    for info in pkgutil.walk_packages(coopmanip.__path__, "coopmanip."):
        internal = any(part.startswith("_") for part in info.name.split("."))
        # coopmanip.peers runs other simulators for the bench (their packages, not ours)
        if not internal and not info.name.startswith("coopmanip.peers"):
            names.append(info.name)
    return sorted(names)


API = Path(__file__).resolve().parent / "api"


def build(out: str | Path = API) -> Path:
    import warnings

    import pdoc

    # pdoc also walks the packages' submodules, which the list names too: one page each
    warnings.filterwarnings("ignore", message="The module specification")
    out = Path(out)
    pdoc.render.configure(docformat="google", search=True, show_source=True)
    pdoc.pdoc(*public_modules(), output_directory=out)
    return out


if __name__ == "__main__":
    where = build(sys.argv[1]) if len(sys.argv) > 1 else build()
    print(f"wrote {where / 'index.html'}")
