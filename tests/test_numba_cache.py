"""deform_lab.numba_cache: a kernel cache built from other sources is removed, once."""

from deform_lab.numba_cache import package_roots, refresh, sources_digest


def _package(root):
    pkg = root / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "kern.py").write_text("import numba\n\n@numba.njit(cache=True)\ndef f(x):\n    return x\n")
    (pkg / "plain.py").write_text("X = 1\n")
    return pkg


def _cache(pkg):
    for name in ("kern.f-4.py311.nbi", "kern.f-4.py311.1.nbc"):
        (pkg / "__pycache__" / name).write_bytes(b"x")


def _cached(pkg):
    return sorted(p.name for p in (pkg / "__pycache__").iterdir() if p.suffix in (".nbi", ".nbc"))


def test_a_changed_compiled_module_drops_every_cached_kernel_and_only_then(tmp_path):
    pkg = _package(tmp_path)
    _cache(pkg)
    assert refresh([pkg]) is True and _cached(pkg) == []  # no digest yet: built from unknown sources
    _cache(pkg)
    assert refresh([pkg]) is False and len(_cached(pkg)) == 2  # the same sources: kept
    (pkg / "plain.py").write_text("X = 2\n")  # a module without numba: kept
    assert refresh([pkg]) is False and len(_cached(pkg)) == 2
    (pkg / "kern.py").write_text((pkg / "kern.py").read_text() + "# changed\n")
    assert refresh([pkg]) is True and _cached(pkg) == []
    (pkg / "kern.py").write_text((pkg / "kern.py").read_text() + "# again\n")
    assert refresh([pkg]) is False  # changed, but nothing was cached: nothing to remove (the digest is kept)
    _cache(pkg)
    assert refresh([pkg]) is False and len(_cached(pkg)) == 2  # built from these sources: kept


def test_the_digest_covers_every_module_of_the_project_that_uses_numba():
    from deform_lab.numba_cache import _compiled_sources

    rel = {f"{f.parent.name}/{f.name}" for f in _compiled_sources(package_roots())}
    assert {"deform_env/geometry.py", "deform_env/kernels.py", "deform_env/metrics.py", "deform/goals.py"} <= rel, sorted(rel)
    assert len(sources_digest()) == 64


def test_a_cache_kept_elsewhere_is_left_alone_with_a_warning(tmp_path, monkeypatch):
    import pytest

    pkg = _package(tmp_path)
    _cache(pkg)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    with pytest.warns(UserWarning, match="NUMBA_CACHE_DIR"):
        assert refresh([pkg]) is False
    assert len(_cached(pkg)) == 2


def test_the_deform_command_checks_the_cache_first(monkeypatch, capsys):
    """``deform`` refreshes the kernel cache before its subcommand runs (an edited checkout's
    ``deform run`` must not load kernels of older sources)."""
    import deform_lab.cli as cli
    import deform_lab.numba_cache as nc

    order = []
    monkeypatch.setattr(nc, "refresh", lambda: order.append("refresh") or True)
    parser = cli.build_parser()
    args = parser.parse_args(["scenarios"])
    monkeypatch.setattr(cli, "build_parser", lambda: type("P", (), {"parse_args": lambda self, argv: args})())
    monkeypatch.setattr(args, "func", lambda a: order.append("command") or 0)
    assert cli.main(["scenarios"]) == 0
    assert order == ["refresh", "command"]
    assert "cache was removed" in capsys.readouterr().err
