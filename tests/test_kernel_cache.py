"""The kernel cache's rule (ocbf_traffic/kernel_cache.py): numba's cache files of the
package are dropped when, and only when, any of its Python sources changed."""

from __future__ import annotations

from pathlib import Path

from ocbf_traffic.kernel_cache import STAMP, drop_stale


def _package(root: Path) -> list[Path]:
    (root / "sub" / "__pycache__").mkdir(parents=True)
    (root / "__pycache__").mkdir(exist_ok=True)
    (root / "a.py").write_text("A = 1\n")
    (root / "sub" / "b.py").write_text("B = 2\n")
    return _caches(root)


def _caches(root: Path) -> list[Path]:
    files = [root / "__pycache__" / "a.f-3.py311.nbi", root / "__pycache__" / "a.f-3.py311.1.nbc",
             root / "sub" / "__pycache__" / "b.g-9.py311.nbi"]
    for f in files:
        f.write_bytes(b"cached")
    return files


def test_caches_are_dropped_when_any_source_changes(tmp_path: Path) -> None:
    caches = _package(tmp_path)
    keep = tmp_path / "__pycache__" / "a.cpython-311.pyc"  # Python's own cache stays
    keep.write_bytes(b"pyc")
    assert drop_stale(tmp_path)  # no stamp yet: compiled from unknown sources
    assert not any(f.exists() for f in caches) and keep.exists()
    assert (tmp_path / STAMP).is_file()
    caches = _caches(tmp_path)  # the kernels compiled again
    assert not drop_stale(tmp_path)  # same sources: kept
    assert all(f.exists() for f in caches)
    (tmp_path / "sub" / "b.py").write_text("B = 3\n")  # a callee's module edited
    assert drop_stale(tmp_path)
    assert not any(f.exists() for f in caches)
    caches = _caches(tmp_path)
    (tmp_path / "c.py").write_text("")  # a new module counts too
    assert drop_stale(tmp_path) and not any(f.exists() for f in caches)


def test_the_installed_package_is_stamped_with_its_own_sources() -> None:
    """Importing the package stamped its cache with the sources it runs."""
    import ocbf_traffic
    from ocbf_traffic.kernel_cache import sources_hash

    root = Path(ocbf_traffic.__file__).parent
    assert (root / STAMP).read_text().strip() == sources_hash(root)
    assert not drop_stale(root)
