"""The one way the project writes a file: atomically (temporary file, fsync, rename).

A file written here is either its old self or complete, never torn: the bytes go to a hidden
temporary file in the same folder, which is flushed to disk and then renamed over the final name
(a symbolic link's target when the final name is a link: the link stays).
The temporary file's name is unmistakably ours and names the writer's process:
``.NAME.tabletennis-PID-XXXX.tmp`` (plus the writer's suffix, e.g. ``.png``). A process killed
before the rename leaves only the temporary file, which ``remove_stale_temporaries`` clears once
its writer is dead; it never touches any other file (a user's own ``*.tmp`` included). Writers that
need a path of their own (Rerun, matplotlib, video encoders) use ``atomic_output``.

An ``OSError`` raised while writing always names the file (``filename``), so the command line
reports it as one line naming the path and the reason. ``check_writable_folder`` probes a folder
before any work; ``FolderLock`` makes a run folder single-writer.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import os
import re
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from tabletennis.base.errors import UsageError

#: Permissions of every written file (readable by everyone, as ``open`` would make it).
FILE_MODE = 0o644
#: Marker in the name of every temporary file this module makes.
TEMPORARY_MARKER = ".tabletennis-"
#: A temporary file of this module: ``.NAME.tabletennis-PID-RANDOM.tmp[SUFFIX]``.
_TEMPORARY_NAME = re.compile(r"^\..+\.tabletennis-(\d+)-[^.]+\.tmp(\.[A-Za-z0-9]+)?$")
#: Name of the lock file of a folder (see ``FolderLock``).
LOCK_NAME = ".tabletennis.lock"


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


def _named(exc: OSError, path: Path) -> OSError:
    """``exc`` with ``filename`` set to ``path`` when the system did not name a file."""
    if exc.filename is not None:
        return exc
    named = OSError(exc.errno, exc.strerror or str(exc), str(path))
    named.__cause__ = exc
    return named


def temporary_prefix(path: Path) -> str:
    """The name prefix of this process's temporary files for ``path``."""
    return f".{path.name}{TEMPORARY_MARKER}{os.getpid()}-"


def write_target(path: str | os.PathLike) -> Path:
    """The file a write of ``path`` replaces: ``path``, or the file a symbolic link names.

    Writing through a link replaces the link's target (as an editor does), so the link stays a
    link and its target is never left stale beside a new regular file.

    Raises:
        OSError: a symbolic link loop (``filename`` set).
    """
    path = Path(path)
    if not path.is_symlink():
        return path
    try:
        return Path(os.path.realpath(path, strict=False))
    except OSError as exc:
        raise _named(exc, path) from exc


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    The writer writes the whole file to the yielded path; when the block ends without an
    exception the file is fsynced and renamed over ``path``; on any exception (also
    ``KeyboardInterrupt``) it is removed and ``path`` is left as it was.

    Args:
        path: the final file.
        suffix: extra suffix of the temporary file, for writers that pick a format by it
            (e.g. ``".png"``): the temporary file is ``.NAME.tabletennis-PID-XXXX.tmp`` +
            ``suffix``.

    Yields:
        The temporary path to write.

    Raises:
        OSError: the file cannot be written; its ``filename`` is always set.
    """
    path = write_target(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(path.parent, path.name)  # a killed writer's, of this file
        fd, name = tempfile.mkstemp(
            dir=path.parent, prefix=temporary_prefix(path), suffix=f".tmp{suffix}"
        )
    except OSError as exc:
        raise _named(exc, path) from exc
    os.close(fd)
    tmp = Path(name)
    try:
        try:
            yield tmp
            with open(tmp, "rb+") as handle:
                os.fsync(handle.fileno())
            os.chmod(tmp, FILE_MODE)
            os.replace(tmp, path)
        except OSError as exc:
            if exc.filename == str(tmp):  # the user knows the final name, not ours
                exc.filename = str(path)
            raise _named(exc, path) from exc
        _fsync_folder(path.parent)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def incomplete_write_error(path: str | os.PathLike, what: str) -> OSError:
    """The ``OSError`` for a writer that reported no error but left an incomplete file.

    (Rerun's file sink only logs its write errors.) ``ENOSPC`` when the folder's file system
    is full, else ``EIO``; ``filename`` is ``path``.
    """
    path = Path(path)
    try:
        full = os.statvfs(path.parent).f_bavail == 0
    except OSError:
        full = False
    if full:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    return OSError(errno.EIO, f"{what} could not be written completely", str(path))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists (on this machine)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def is_our_temporary(path: Path) -> bool:
    """Whether ``path`` is a temporary file of ``atomic_output`` (of any process)."""
    return _TEMPORARY_NAME.match(path.name) is not None


def remove_stale_temporaries(folder: str | os.PathLike, name: str = "") -> list[Path]:
    """Delete the temporary files that killed writers left in ``folder`` (not recursive).

    Only files named by ``atomic_output`` whose writing process is gone are deleted; a user's
    own ``*.tmp`` files and a live writer's temporaries stay.

    Args:
        folder: the folder.
        name: only the temporaries of this final file name (default: of every file).

    Returns:
        The deleted files.
    """
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    pattern = (
        f".{glob.escape(name)}{TEMPORARY_MARKER}*.tmp*" if name else f".*{TEMPORARY_MARKER}*.tmp*"
    )
    for candidate in folder.glob(pattern):
        match = _TEMPORARY_NAME.match(candidate.name)
        if match is None or not candidate.is_file() or pid_alive(int(match.group(1))):
            continue
        candidate.unlink(missing_ok=True)
        removed.append(candidate)
    return removed


def check_writable_folder(folder: str | os.PathLike, what: str) -> None:
    """Raise ``UsageError`` unless a file can be created in ``folder`` (or its nearest parent).

    The check creates (and deletes) one temporary file of ours, so it sees read-only file
    systems, permissions and full inode tables as the real write would; for a folder that does
    not exist yet, the nearest existing ancestor is probed (the write would create the rest).

    Args:
        folder: the folder the output will be written into.
        what: how to name the output in the message (e.g. ``"--out runs/a/policy.json"``).
    """
    folder = Path(folder)
    probe_in = next((p for p in (folder, *folder.parents) if p.exists()), Path("."))
    try:
        if not probe_in.is_dir():
            raise UsageError(f"cannot write {what}: {probe_in} is not a folder")
        fd, name = tempfile.mkstemp(
            dir=probe_in, prefix=f".probe{TEMPORARY_MARKER}{os.getpid()}-", suffix=".tmp"
        )
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise UsageError(f"cannot write {what}: {probe_in}: {reason}") from None
    os.close(fd)
    os.unlink(name)


class FolderLock:
    """An exclusive lock on a folder while one process writes it (``with FolderLock(dir): ...``).

    The lock is the file ``DIR/.tabletennis.lock``, created exclusively (never through a
    symbolic link) with the owner's process id and held with ``flock``: the kernel releases it
    when the owner dies, however it dies, so a lock file left by a dead process is recognised as
    stale (and taken over). It is removed on a normal exit. A second writer gets ``UsageError``
    naming the owner's pid.

    Args:
        folder: the folder to lock (must exist).
        what: how to name the folder's writer in the message (e.g. ``"training run"``).
    """

    def __init__(self, folder: str | os.PathLike, what: str = "run") -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.what = what
        self._fd: int | None = None

    def _owner(self) -> str:
        try:
            text = self.path.read_text().strip()
        except OSError:
            return "another process"
        return f"process {text}" if text.isdigit() else "another process"

    def _open(self) -> int:
        """Open the lock file: created exclusively, or an existing regular file of ours.

        Never through a symbolic link (``O_NOFOLLOW``), never a file with other names (hard
        links): writing the pid there would overwrite someone else's file.
        """
        flags = os.O_RDWR | os.O_CLOEXEC | os.O_NOFOLLOW
        try:
            return os.open(self.path, flags | os.O_CREAT | os.O_EXCL, FILE_MODE)
        except FileExistsError:
            pass
        except OSError as exc:
            raise _named(exc, self.path) from exc
        try:
            fd = os.open(self.path, flags)
        except FileNotFoundError:  # its owner removed it meanwhile: create it again
            return self._open()
        except OSError as exc:
            if exc.errno == errno.ELOOP:  # a symbolic link
                raise UsageError(
                    f"{self.path} is a symbolic link, not a lock file: remove it"
                ) from None
            raise _named(exc, self.path) from exc
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
            os.close(fd)
            raise UsageError(f"{self.path} is not a lock file of ours (a link or special file): "
                             "remove it")  # fmt: skip
        return fd

    def acquire(self) -> None:
        """Take the lock or raise ``UsageError`` (a live owner) / ``OSError`` (the folder)."""
        import fcntl

        while True:
            fd = self._open()
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise UsageError(
                        f"{self.folder} is being written by {self._owner()} (another {self.what}); "
                        f"wait for it to end or pass another --out"
                    ) from None
                raise _named(exc, self.path) from exc
            # The file may have been removed (and re-created) by its owner's exit meanwhile.
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except OSError as exc:  # a full disk
            os.close(fd)
            raise _named(exc, self.path) from exc
        self._fd = fd

    def release(self) -> None:
        """Remove the lock file and release the lock."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc_info) -> None:
        self.release()
