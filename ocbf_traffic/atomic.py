"""Files written whole or not at all: a temporary name next to the target, then a rename.

Readers (a sweep resuming, a user's notebook, the next run) never see half a file, and an
interruption never leaves a corrupt result where a good one was.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path`` (hidden, ending in ``.tmp``); when the block
    ends, rename it onto ``path``, or remove it if the block raised."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(text: str, path: Path) -> None:
    """Write ``text`` to ``path`` atomically."""
    with replacing(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(data: Mapping[str, Any], path: Path) -> None:
    """Write ``data`` as indented JSON (non-JSON values as ``str``) atomically."""
    write_text_atomic(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n", path)


def write_parquet_atomic(df: Any, path: Path) -> None:
    """Write a pandas DataFrame (without its index) or a pyarrow Table as Parquet atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = df if isinstance(df, pa.Table) else pa.Table.from_pandas(df, preserve_index=False)
    with replacing(path) as tmp:
        pq.write_table(table, tmp)
