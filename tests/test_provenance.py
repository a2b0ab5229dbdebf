"""The provenance record of a results file: the solver libraries CasADi bundles."""

from __future__ import annotations

import re

from deform_env.provenance import bundled_solvers, provenance


def test_provenance_names_casadis_solver_libraries():
    """IPOPT, MUMPS, fatrop and BLASFEO ship inside the CasADi wheel, not as Python packages:
    their versions are read from the library files and recorded beside casadi's."""
    found = bundled_solvers()
    assert re.fullmatch(r"3\.\d+\.\d+", found["ipopt"] or ""), found
    assert re.fullmatch(r"\d+\.\d+\.\d+", found["mumps"] or ""), found
    assert re.fullmatch(r"\d+\.\d+\.\d+", found["fatrop"] or ""), found
    assert re.fullmatch(r"\d+\.\d+\.\d+(\.\d+)?", found["blasfeo"] or ""), found
    versions = provenance(1)["versions"]
    assert versions["casadi"] and all(versions[k] == found[k] for k in ("ipopt", "mumps", "fatrop", "blasfeo"))


def test_a_missing_casadi_gives_none(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "casadi" else real(name, *a))
    assert bundled_solvers() == {"ipopt": None, "mumps": None, "fatrop": None, "blasfeo": None}
