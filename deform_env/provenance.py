"""Where a result came from: the code version and the software and machine it ran on.

:func:`code_version` is ``"<version>+g<commit>"`` (``.dirty`` when the working tree has
uncommitted changes to tracked files); every evaluation row carries it, so a table can refuse
rows made by other code.  :func:`provenance` is the whole record a results file starts with.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["code_version", "git_commit", "openblas_cores", "blas_kernel", "numpy_simd", "numerics", "bundled_solvers",
           "row_stamp", "is_current", "stamp_label", "provenance", "ROW_SCHEMA", "CODE_PATHS"]

#: the version of the evaluation row layout; rows of another schema are not reused
ROW_SCHEMA = 4  # 4: numerics (OpenBLAS kernel, NumPy SIMD); 3: min_pair_distance, min_pair_distance_settled

_PACKAGES = ("numpy", "scipy", "numba", "pymunk", "casadi", "pot", "torch", "stable-baselines3", "gymnasium", "pettingzoo", "pyrvo")


#: what makes results: a commit that touches none of these (docs, tests, committed rows) keeps the code version
CODE_PATHS = ("deform_env", "policies", "baselines", "train", "deform_lab", "benchmarks", "pyproject.toml", "constraints.txt")


@lru_cache(maxsize=1)
def git_commit() -> tuple[str, bool]:
    """``(commit, dirty)``: the last commit that changed :data:`CODE_PATHS` in the checkout the
    package runs from, and whether those paths differ from it now; ``("unknown", False)``
    outside a git checkout.  Committing docs or rows therefore leaves the code version, and
    rows made before it stay reusable."""
    root = Path(__file__).resolve().parents[1]
    git = ["git", "-C", str(root)]
    try:
        commit = subprocess.run([*git, "log", "-1", "--format=%h", "--abbrev=12", "--", *CODE_PATHS], capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run([*git, "diff", "--quiet", "HEAD", "--", *CODE_PATHS], capture_output=True, timeout=10).returncode != 0
    except (OSError, subprocess.SubprocessError):
        return "unknown", False
    return commit or "unknown", dirty


def code_version() -> str:
    """``"<version>+g<commit>[.dirty]"`` of the running code."""
    from . import __version__

    commit, dirty = git_commit()
    return f"{__version__}+g{commit}{'.dirty' if dirty else ''}"


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def openblas_cores() -> dict[str, str]:
    """The kernel each loaded OpenBLAS library runs (``{"libscipy_openblas64_": "SkylakeX"}``).

    OpenBLAS picks its kernels for the CPU unless ``OPENBLAS_CORETYPE`` names one, and two
    kernels can round a dot product differently in the last bit; rows record which one ran."""
    import ctypes

    cores: dict[str, str] = {}
    try:
        paths = sorted({ln.split()[-1] for ln in Path("/proc/self/maps").read_text().splitlines() if "openblas" in ln.rsplit("/", 1)[-1].lower()})
    except OSError:
        return cores
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename64_", "openblas_get_corename"):
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                cores[Path(path).name.split("-")[0]] = fn().decode()
                break
    return cores


@lru_cache(maxsize=1)
def blas_kernel() -> str:
    """The kernel of NumPy's and SciPy's OpenBLAS (``"Haswell"``; ``"unknown"`` if none is found).
    ``OPENBLAS_CORETYPE`` picks it; by default OpenBLAS picks one for the CPU."""
    import numpy  # noqa: F401  (loads its OpenBLAS)

    kernels = sorted({v for k, v in openblas_cores().items() if k.startswith("libscipy_openblas")})
    return "+".join(kernels) or "unknown"


def numpy_simd() -> str:
    """The widest SIMD that NumPy's own loops dispatch to here: ``"AVX-512"``, ``"AVX2"`` or
    ``"baseline"``.  ``NPY_DISABLE_CPU_FEATURES`` narrows it (``make results`` does)."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # NumPy 1.x
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    on = {t for t in __cpu_dispatch__ if __cpu_features__.get(t)}
    if any(t == "X86_V4" or t.startswith("AVX512") for t in on):
        return "AVX-512"
    if on & {"X86_V3", "AVX2"}:
        return "AVX2"
    return "baseline"


@lru_cache(maxsize=1)
def numerics() -> str:
    """``"Haswell/AVX2"``: the OpenBLAS kernel and NumPy's SIMD level, the two things besides the
    code that decide the last bit of a result here.

    Two OpenBLAS kernels can round a dot product differently in the last bit, and so can NumPy's
    AVX-512 and AVX2 loops (sums, transcendental functions); over a closed-loop episode that bit
    can change the actions.  So a row is reproduced bit for bit only where it was made with the
    same numerics: every row records them (``numerics``), a resumed sweep reuses only the rows
    of the running numerics, and ``make results`` fixes them (OpenBLAS's Haswell kernel, NumPy's
    AVX2 loops), which every x86-64 CPU with AVX2 and FMA runs."""
    return f"{blas_kernel()}/{numpy_simd()}"


def row_stamp() -> dict[str, Any]:
    """What every result row carries and what makes it current: the code version, the row schema
    and the numerics (:func:`numerics`)."""
    return {"code_version": code_version(), "row_schema": ROW_SCHEMA, "numerics": numerics()}


def is_current(row: dict[str, Any]) -> bool:
    """Whether ``row`` was made by the running code version, row schema and numerics (a resumed
    sweep reuses it instead of running its episode again)."""
    return all(row.get(k) == v for k, v in row_stamp().items())


def stamp_label(row: dict[str, Any]) -> str:
    """``"0.5.0+gabc (row schema 4, numerics Haswell/AVX2)"``: what made ``row``, for messages."""
    v = row.get("code_version") or "no code version"
    parts = [f"row schema {row['row_schema']}"] if row.get("row_schema") is not None else []
    if row.get("numerics"):
        parts.append(f"numerics {row['numerics']}")
    return f"{v} ({', '.join(parts)})" if parts else v


def bundled_solvers() -> dict[str, str | None]:
    """The versions of the solver libraries inside the installed CasADi package (its wheel ships
    them; they are not Python packages): IPOPT and MUMPS, and fatrop and the BLASFEO it runs on
    (the expert's default MPC solver since expert 0.5.0), read from the versioned file names
    (``libipopt.so.3.14.19``, ``libipopt.3.14.19.dylib``), without importing CasADi.  None
    where CasADi is not installed or a library's name carries no full version."""
    import re
    from importlib.util import find_spec

    libs = (("ipopt", "libipopt"), ("mumps", "libcoinmumps"), ("fatrop", "libfatrop"), ("blasfeo", "libblasfeo"))
    out: dict[str, str | None] = dict.fromkeys(k for k, _ in libs)
    spec = find_spec("casadi")
    if spec is None or not spec.submodule_search_locations:
        return out
    names = [f.name for loc in spec.submodule_search_locations for f in Path(loc).iterdir()]
    for key, lib in libs:
        found = [m.group(1) for n in names if (m := re.fullmatch(rf"{lib}(?:\.so)?\.(\d+\.\d+\.\d+(?:\.\d+)?)(?:\.dylib)?", n))]
        if found:
            out[key] = max(found, key=lambda v: tuple(int(x) for x in v.split(".")))
    return out


def provenance(workers: int | None = None) -> dict[str, Any]:
    """The code version, commit, package versions (with CasADi's IPOPT, MUMPS, fatrop and
    BLASFEO, :func:`bundled_solvers`), CPU, cores, workers and the date (UTC)."""
    commit, dirty = git_commit()
    versions = {"python": platform.python_version()}
    for pkg in _PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    versions.update(bundled_solvers())  # casadi's own IPOPT, MUMPS, fatrop and BLASFEO
    return {
        "code_version": code_version(),
        "commit": commit,
        "dirty": dirty,
        "row_schema": ROW_SCHEMA,
        "numerics": numerics(),
        "versions": versions,
        "openblas": openblas_cores(),
        "cpu": _cpu(),
        "cores": os.cpu_count(),
        "workers": workers,
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
