"""numba's on-disk cache of the compiled kernels, kept in step with their sources.

numba's ``cache=True`` checks the source file of the function it loads, and no other: a kernel
that calls a compiled function of *another* module keeps the machine code it was built with
after that function's source changes (for example :func:`deform_env.kernels.sense`, whose ray
cast is in :mod:`deform_env.geometry`).  An installed package does not change under its cache,
but a checkout installed in editable mode does, and a test or a benchmark run there would
measure the old code.

:func:`refresh` removes every cached kernel of the project's packages once the sources of any
module that uses numba differ from those the cache was built from (a SHA-256 of them is kept
beside the cache).  The ``deform`` command, the test suite (``tests/conftest.py``), the
throughput benchmark and ``tests/warm_kernels.py`` call it first; by hand (or first in a
notebook): ``python -m deform_lab.numba_cache``.

Limits: a process that does not call it (a notebook, a script) still loads what is cached, and
one that compiled from sources since edited back can leave kernels the digest then calls
current; run it by hand after such edits.  With ``NUMBA_CACHE_DIR`` set the cache lies
elsewhere: :func:`refresh` then only warns.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import warnings
from pathlib import Path

__all__ = ["PACKAGES", "package_roots", "sources_digest", "refresh"]

#: the project's packages (their compiled kernels call each other's in layer order)
PACKAGES = ("deform_env", "deform_policies", "deform_baselines", "deform_train", "deform_lab")

_STAMP = "numba-sources.sha256"
_USES_NUMBA = re.compile(rb"^\s*(?:import|from) numba\b", re.MULTILINE)  # an import line, not a mention


def package_roots() -> list[Path]:
    """The directories of :data:`PACKAGES` (without importing them), those found."""
    roots = []
    for name in PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            roots.extend(Path(p) for p in spec.submodule_search_locations)
    return roots


def _compiled_sources(roots: list[Path]) -> list[Path]:
    out = []
    for root in roots:
        for f in sorted(root.rglob("*.py")):
            if _USES_NUMBA.search(f.read_bytes()):
                out.append(f)
    return out


def sources_digest(roots: list[Path] | None = None) -> str:
    """SHA-256 (hex) of the modules of ``roots`` (default: :func:`package_roots`) that use
    numba, their paths relative to their package and their bytes."""
    roots = package_roots() if roots is None else roots
    h = hashlib.sha256()
    for f in _compiled_sources(roots):
        rel = next(f.relative_to(r.parent) for r in roots if f.is_relative_to(r))
        h.update(str(rel).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def refresh(roots: list[Path] | None = None) -> bool:
    """Remove the cached kernels (``*.nbi``, ``*.nbc``) under ``roots`` (default: the project's
    packages) if their compiled modules' sources changed since the last call (or no digest was
    kept yet); True if it removed any.

    The digest is kept in the first root's ``__pycache__``; where that cannot be written (an
    installation without write access) nothing is removed and False is returned."""
    roots = package_roots() if roots is None else roots
    if not roots:
        return False
    if os.environ.get("NUMBA_CACHE_DIR"):
        warnings.warn(f"NUMBA_CACHE_DIR is set ({os.environ['NUMBA_CACHE_DIR']}): the kernel cache there is not checked against the sources",
                      stacklevel=2)
        return False
    digest = sources_digest(roots)
    stamp = roots[0] / "__pycache__" / _STAMP
    try:
        if stamp.exists() and stamp.read_text().strip() == digest:
            return False
        removed = False
        for root in roots:
            for pattern in ("*.nbi", "*.nbc"):
                for f in root.rglob(pattern):
                    f.unlink(missing_ok=True)
                    removed = True
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest + "\n")
    except OSError:
        return False
    return removed


if __name__ == "__main__":
    print("removed the stale kernel cache" if refresh() else "no stale kernels cached")
