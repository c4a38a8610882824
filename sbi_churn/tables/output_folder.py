"""Write an output folder as a whole: a temporary sibling renamed into place, under a lock.

:func:`atomic_folder` is how ``fit`` and ``forecast`` (and :func:`~sbi_churn.inference.
model_store.save_model`) replace a folder: a reader sees the previous outputs or the new
ones, never a mix; a writer that dies leaves the previous folder in place (put back by the
next writer if it died between its two renames); a second writer is refused at once.
"""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .errors import SbiChurnError

__all__ = ["atomic_folder"]


@contextmanager
def atomic_folder(directory: str | Path, *, owned: Iterable[str] = ()) -> Iterator[Path]:
    """Write ``directory`` as a whole: yields an empty temporary folder to write into.

    On entry, takes a lock beside the folder (``.<name>.lock``), refusing with a one-line
    :class:`~sbi_churn.tables.errors.SbiChurnError` when another process holds it, and makes the
    sibling ``.<name>.tmp-<pid>-<random>``. On a clean exit, the entries of an existing
    ``directory`` that the new folder lacks are carried over (hard links, else copies),
    except the names in ``owned`` (the writer's own outputs: an old copy it did not write
    this time belongs to an older run); then the old folder is moved aside, the new one
    renamed into place and the old one deleted. If the block raises, the temporary folder is
    deleted and ``directory`` is left as it was.

    An existing ``directory`` must be empty or hold a stored fit (``model.json``): replacing
    any other folder could move files that are not ours.
    """
    target = Path(directory).resolve()
    parent = target.parent
    if target.exists() and not target.is_dir():
        raise SbiChurnError(f"{directory}: is a file, not a folder; give a folder to write to")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SbiChurnError(f"{parent}: cannot create the folder ({exc.strerror})") from exc
    with _FolderLock(target, shown=directory):
        _recover_stale_siblings(target)
        _check_replaceable(target, shown=directory)
        work = parent / f".{target.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}"
        try:
            work.mkdir()
        except OSError as exc:
            raise SbiChurnError(
                f"{parent}: cannot write a temporary folder beside {target.name} "
                f"({exc.strerror}); the folder's parent must be writable"
            ) from exc
        try:
            yield work
            if target.is_dir():
                _carry_over(target, work, skip=set(owned))
            _sync_tree(work)
            _swap_in(work, target)
        except BaseException:
            shutil.rmtree(work, ignore_errors=True)
            raise


def _check_replaceable(target: Path, *, shown: Any) -> None:
    if not target.is_dir():
        return
    cwd = Path.cwd().resolve()
    if cwd == target or target in cwd.parents:
        raise SbiChurnError(
            f"{shown}: is the current folder (or holds it), and writing a fit replaces the "
            "folder as a whole; run from outside it, or give another output folder"
        )
    if any(target.iterdir()) and not (target / "model.json").is_file():
        raise SbiChurnError(
            f"{shown}: is not empty and holds no stored fit (no model.json); a fit replaces "
            "its output folder as a whole, so give a new or empty folder, or a previous fit's"
        )


def _sibling_prefixes(target: Path) -> tuple[str, str]:
    return f".{target.name}.tmp-", f".{target.name}.old-"


def _recover_stale_siblings(target: Path) -> None:
    """Tidy after a writer that died (called under the lock, so no writer is live).

    Temporary folders are deleted. A folder moved aside (``.<name>.old-*``) while ``<name>``
    is missing is the previous fit of a writer killed between its two renames: it is put
    back, so a failure of this write leaves it in place too.
    """
    tmp_prefix, old_prefix = _sibling_prefixes(target)
    old = []
    for entry in target.parent.iterdir():
        if entry.name.startswith(tmp_prefix):
            shutil.rmtree(entry, ignore_errors=True)
        elif entry.name.startswith(old_prefix):
            old.append(entry)
    old.sort(key=lambda p: p.stat().st_mtime)
    if old and not target.exists():
        os.rename(old.pop(), target)
    for entry in old:
        shutil.rmtree(entry, ignore_errors=True)


def _carry_over(old: Path, new: Path, *, skip: set[str]) -> None:
    """Link (or copy) into ``new`` each entry of ``old`` it lacks, except names in ``skip``."""
    for entry in old.iterdir():
        if entry.name in skip or os.path.lexists(new / entry.name):
            continue
        _link_tree(entry, new / entry.name)


def _link_tree(src: Path, dst: Path) -> None:
    if src.is_symlink():
        os.symlink(os.readlink(src), dst)
    elif src.is_dir():
        dst.mkdir()
        shutil.copystat(src, dst)
        for entry in src.iterdir():
            _link_tree(entry, dst / entry.name)
    else:
        try:
            # A hard link costs no copy, and the old folder stays untouched until the swap.
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)


def _sync_tree(folder: Path) -> None:
    """fsync every file and folder under ``folder``, so a power cut after the rename cannot
    leave the new names pointing at empty files (best effort where the OS refuses)."""
    for root, _, files in os.walk(folder):
        for name in [*files, "."]:
            path = os.path.join(root, name)
            if not os.path.islink(path):
                _fsync(path)


def _swap_in(work: Path, target: Path) -> None:
    if not target.exists():
        os.rename(work, target)
    else:
        # No portable atomic exchange of two folders: between these two renames ``target`` is
        # briefly missing, and a writer killed there leaves the old fit in ``.<name>.old-*``,
        # which the next writer puts back (_recover_stale_siblings).
        aside = (
            target.parent / f"{_sibling_prefixes(target)[1]}{os.getpid()}-{secrets.token_hex(4)}"
        )
        os.rename(target, aside)
        try:
            os.rename(work, target)
        except BaseException:
            os.rename(aside, target)
            raise
        shutil.rmtree(aside, ignore_errors=True)
    _fsync(target.parent)


def _fsync(path: str | Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class _FolderLock:
    """An exclusive, non-blocking lock on ``.<name>.lock`` beside a folder.

    ``flock`` (``msvcrt.locking`` on Windows) rather than a bare ``O_EXCL`` file: the OS
    drops the lock when its process dies, even by SIGKILL, so a crashed writer never leaves a
    stale lock behind. The file holds the writer's pid, for the refusal message.
    """

    def __init__(self, target: Path, *, shown: Any) -> None:
        self.path = target.parent / f".{target.name}.lock"
        self.shown = shown
        self.fd: int | None = None

    def __enter__(self) -> _FolderLock:
        for _ in range(10):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                _lock_fd(fd)
            except OSError:
                holder = os.read(fd, 32).decode(errors="replace").strip()
                os.close(fd)
                who = f" (pid {holder})" if holder.isdigit() else ""
                raise SbiChurnError(
                    f"{self.shown}: another sbi-churn process{who} is writing this folder right "
                    "now; wait for it to finish, or write to another folder"
                ) from None
            # The holder we waited on may have unlinked the file before we locked it: then
            # our lock is on an orphan, and a third process could lock a new file. Retry.
            try:
                current = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                current = False
            if current:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self.fd = fd
                return self
            os.close(fd)
        raise SbiChurnError(f"{self.path}: could not take the lock; try again")

    def __exit__(self, *exc: Any) -> None:
        assert self.fd is not None
        try:
            # Unlinked while still locked: a waiter that opened it retries (see __enter__).
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None


def _lock_fd(fd: int) -> None:
    """Lock an open file exclusively, or raise OSError at once if another holds it."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        import msvcrt

        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
    else:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
