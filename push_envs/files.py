"""Files written whole or not at all, for every layer of the project.

:func:`atomic_write` hands out a private temporary path beside the target and renames it
onto the target only when the block ends without an exception, so a reader never sees
half a file and a crash, a full disk or Ctrl-C leaves the previous file intact.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_write"]


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], *, suffix: str = "") -> Iterator[Path]:
    """A temporary path to write; it replaces ``path`` when the block ends cleanly.

    Args:
        path: the file to write (its folder is created if needed).
        suffix: ending of the temporary name, for writers that insist on one (``".npz"``
            for ``numpy.savez``).

    Yields:
        The temporary path, in ``path``'s folder (a rename is atomic only within one file
        system), not yet created. It is removed if the block raises.

    Raises:
        OSError: as the writer or the rename raise it (a full disk, say), with
            ``path`` unchanged.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    # a name of this process and call alone (created by the writer, with its usual mode)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{suffix}")
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
