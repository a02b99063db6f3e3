"""numba's on-disk cache of the compiled kernels, kept consistent with the sources.

numba keys a cached kernel on its own file only (its path, size and time): a kernel that
calls or inlines a compiled function of another module is loaded from the cache after
that other module was edited, with the old callee's code or types (seen as ``SystemError:
CPUDispatcher(...) returned a result with an exception set``). The rule here: a cached
kernel is only ever loaded by the sources that compiled it. The package's Python sources
are hashed when it is imported; where the hash differs from the one the cache was filled
under (``__pycache__/kernel-sources.sha256`` of the package), every cache file of the
package is dropped first, and the kernels compile again on first use (about 25 s).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

#: The file beside the package's own ``__pycache__`` that records the sources' hash.
STAMP = Path("__pycache__") / "kernel-sources.sha256"
#: numba's cache files: the index and the compiled code of each kernel.
CACHE_SUFFIXES = (".nbi", ".nbc")


def sources_hash(root: Path) -> str:
    """The hash of every Python source under ``root`` (relative paths and contents)."""
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()


def drop_stale(root: Path) -> bool:
    """Drop the numba cache files under ``root`` if they were compiled from other sources
    than those there now (or from unknown ones); returns whether it dropped them. A package
    folder that cannot be written (a read-only install) is left as it is."""
    digest = sources_hash(root)
    stamp = root / STAMP
    try:
        if stamp.read_text().strip() == digest:
            return False
    except OSError:
        pass
    try:
        for f in root.rglob("*"):
            if f.suffix in CACHE_SUFFIXES:
                f.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest + "\n")
    except OSError:
        return False
    return True
