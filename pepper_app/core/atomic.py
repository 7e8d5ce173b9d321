"""Crash-safe writes: a file or a directory a later run reads is replaced whole or not at all.

Every file the app writes for a later run to read (per-user adapters and
preference models, checkpoints, trained models, study files) goes through here:
the new version is written beside the old one under a temporary name, flushed
to disk (`fsync` of the file, then of its directory) and renamed over the old
one. A process killed at any moment (SIGKILL, power loss after the fsync) leaves
either the previous version or the new one, never a torn mix.

- `atomic_path(path)`: a context manager yielding a temporary path for a
  library writer (`save_file(tensors, str(tmp))`, `torch.save(obj, tmp)`);
  on a clean exit it is fsynced and renamed onto `path`.
- `write_bytes` / `write_text`: the common case in one call.
- `atomic_dir(path)`: a directory replaced as a unit (an adapter's weights,
  optimiser state and metadata belong together). On Linux the two directories
  are swapped with `renameat2(RENAME_EXCHANGE)`, one atomic step; elsewhere the
  old one is first moved aside, and `recover_dir` (called by `atomic_dir` and
  by readers) moves it back if a kill fell between the two renames.

Temporary names start with "." and end in ".tmp" and carry the writer's pid;
leftovers of a killed writer are removed by the next write to the same target.
Thread-safe as far as the file system is: two writers of one target in one
process must hold their own lock (the last rename wins, whole).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
_OLD = ".old"


def fsync_dir(path: Path) -> None:
    """Flush a directory's entries (a rename is durable only once its directory is)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a directory; the rename still stands
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _tmp_name(target: Path) -> Path:
    return target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale(target: Path) -> None:
    """Delete temporaries of `target` left by writers that no longer run."""
    parent = target.parent
    if not parent.is_dir():
        return
    prefix = f".{target.name}."
    for entry in parent.iterdir():
        name = entry.name
        if not (name.startswith(prefix) and (name.endswith(".tmp") or name.endswith(_OLD))):
            continue
        parts = name[len(prefix) :].split(".")
        if parts and parts[0].isdigit() and not _pid_alive(int(parts[0])):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    entry.unlink()


@contextlib.contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on a clean exit it replaces `path` durably.

    On an exception the temporary is removed and `path` is untouched.

    Raises:
        OSError: the directory cannot be written, or the disk is full.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(target)
    tmp = _tmp_name(target)
    try:
        yield tmp
        _fsync_file(tmp)
        os.replace(tmp, target)
        fsync_dir(target.parent)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_bytes(path: Path | str, data: bytes) -> None:
    """Replace `path` with `data`, whole or not at all."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)


def write_text(path: Path | str, text: str, encoding: str = "utf-8") -> None:
    """Replace `path` with `text`, whole or not at all."""
    write_bytes(path, text.encode(encoding))


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2); False where the call is unavailable."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p]
    renameat2.argtypes += [ctypes.c_uint]
    renameat2.restype = ctypes.c_int
    rc = renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def recover_dir(target: Path | str) -> None:
    """Put back the previous version of `target` if a writer died between two renames."""
    target = Path(target)
    if target.exists() or not target.parent.is_dir():
        return
    prefix = f".{target.name}."
    olds = sorted(
        (e for e in target.parent.iterdir() if e.name.startswith(prefix) and e.name.endswith(_OLD)),
        key=lambda e: e.stat().st_mtime,
    )
    if olds:
        os.rename(olds[-1], target)
        fsync_dir(target.parent)


def _fsync_tree(root: Path) -> None:
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            _fsync_file(Path(dirpath) / name)
        fsync_dir(Path(dirpath))


@contextlib.contextmanager
def atomic_dir(path: Path | str, *, keep: bool = True) -> Iterator[Path]:
    """Yield an empty temporary directory; on a clean exit it replaces directory `path`.

    Args:
        path: the directory to replace (created if absent; its parent too).
        keep: copy the files of the current `path` that the writer did not write
            into the new version (one part of a directory can be rewritten
            without losing the rest).

    Raises:
        OSError: the directory cannot be written, or the disk is full.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    recover_dir(target)
    remove_stale(target)
    tmp = _tmp_name(target)
    tmp.mkdir()
    try:
        yield tmp
        if keep and target.is_dir():
            for entry in target.iterdir():
                dest = tmp / entry.name
                if dest.exists() or entry.name.endswith(".tmp"):
                    continue
                if entry.is_dir():
                    shutil.copytree(entry, dest)
                else:
                    shutil.copy2(entry, dest)
        _fsync_tree(tmp)
        if not target.exists():
            os.rename(tmp, target)
        elif not _exchange(tmp, target):
            old = target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}{_OLD}")
            os.rename(target, old)
            os.rename(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        fsync_dir(target.parent)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
