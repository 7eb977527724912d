"""The one way the project writes a file: atomically (temporary file, fsync, rename).

A file written here is either its old self or complete, never torn: the bytes go to a hidden
temporary file in the same folder (``.NAME.XXXX.tmp``), which is flushed to disk and then renamed
over the final name. A process killed before the rename leaves only the temporary file, which
``remove_stale_temporaries`` clears. Writers that need a path of their own (Rerun, matplotlib,
video encoders) use ``atomic_output``.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

#: Permissions of every written file (readable by everyone, as ``open`` would make it).
FILE_MODE = 0o644
#: Globs of the temporary files this module leaves when a writer is killed.
TEMPORARY_GLOBS = (".*.tmp", ".*.tmp.*")


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (best effort: not every file system allows it)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    The writer writes the whole file to the yielded path; when the block ends without an
    exception the file is fsynced and renamed over ``path``; on any exception (also
    ``KeyboardInterrupt``) it is removed and ``path`` is left as it was.

    Args:
        path: the final file.
        suffix: extra suffix of the temporary file, for writers that pick a format by it
            (e.g. ``".png"``): the temporary file is ``.NAME.XXXX.tmp`` + ``suffix``.

    Yields:
        The temporary path to write.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{suffix}")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
        _fsync_folder(path.parent)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def remove_stale_temporaries(folder: str | os.PathLike) -> None:
    """Delete the temporary files that killed writers left in ``folder`` (not recursive)."""
    for pattern in TEMPORARY_GLOBS:
        for stale in Path(folder).glob(pattern):
            stale.unlink(missing_ok=True)
