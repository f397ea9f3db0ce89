"""Atomic file output: every file appears whole or not at all, and a folder's summary file (its
``metrics.json``, ``check.json``, ``finetune.json``) is removed before the folder's other files are
rewritten and written last, so that a folder with a summary holds the files of one run only.
Each file's data reaches the disk before its rename, and the rename before the set returns
(``fsync`` of the file, then of its folder), so that a power cut leaves the previous file or the
new one, never an empty one under the new name."""

from __future__ import annotations

import errno
import glob
import json
import math
import os
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from vdinv.errors import InputError


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it onto ``path``."""
    with file_set() as stage:
        return stage(path, write)


@contextmanager
def file_set() -> Iterator[Callable[[str | Path, Callable[[Path], None]], Path]]:
    """Files that appear together: ``stage(path, write)`` calls ``write(tmp)`` on a temporary file
    beside ``path``; when the block ends, every staged file is renamed onto its path, in the order
    staged (files that others reference first). An error in the block leaves no file of the set
    and no temporary one; a path that is a folder is refused before any file moves. A rename that
    fails (a file the user may not replace) puts back the files the set had already replaced, so
    that the set's paths hold all new files or all previous ones, and its error names the file it
    was renaming onto. Each rename is atomic: a reader sees a previous file or a new one."""
    staged: list[tuple[Path, Path]] = []

    def stage(path: str | Path, write: Callable[[Path], None]) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        _remove_orphans(path)
        tmp = _temporary(path)
        staged.append((tmp, path))
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file ordinary permissions
        _sync(tmp)
        return path

    try:
        yield stage
        for _, path in staged:  # the one refusal a rename meets in practice: before any file moves
            if path.is_dir():
                raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        _replace_all(staged)
        for folder in dict.fromkeys(path.parent for _, path in staged):
            _sync(folder)
    finally:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)


def _sync(path: Path) -> None:
    """Flush a file's data, or a folder's entries, to the disk (``fsync``). File systems and
    platforms that cannot sync a folder (Windows opens none) skip it; a file that cannot be
    opened is an ``OSError``, as its data would not be known to be on the disk."""
    folder = path.is_dir()
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) * folder)
    except OSError:
        if folder:
            return
        raise
    try:
        os.fsync(fd)
    except OSError as err:
        if err.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):  # cannot be synced here: nothing lost
            raise
    finally:
        os.close(fd)


def _temporary(path: Path) -> Path:
    """A new empty file beside ``path``, named as :func:`_remove_orphans` recognises."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{_writer()}.", suffix=path.suffix)
    os.close(fd)
    return Path(tmp)


def _replace_all(staged: list[tuple[Path, Path]]) -> None:
    """Renames each ``(tmp, path)`` of ``staged`` onto its path, keeping a second name (a hard
    link, else a copy) of every previous file until all are in place, and putting those back if
    a rename fails."""
    done: list[tuple[Path, Path | None]] = []  # each replaced path and its previous file's second name
    try:
        for tmp, path in staged:
            previous = None
            try:
                previous = _second_name(path)
                os.replace(tmp, path)
            except OSError as err:
                if previous is not None:
                    previous.unlink(missing_ok=True)
                raise OSError(err.errno, err.strerror, str(path)) from None
            done.append((path, previous))
    except BaseException:
        for path, previous in reversed(done):  # best effort: the error that stopped the set is the one raised
            try:
                if previous is None:
                    path.unlink(missing_ok=True)
                else:
                    os.replace(previous, path)
            except OSError:
                pass
        raise
    for _, previous in done:
        if previous is not None:
            previous.unlink(missing_ok=True)


def _second_name(path: Path) -> Path | None:
    """A temporary second name beside ``path`` for the file there now (None: there is none)."""
    if not path.is_file():
        return None
    spare = _temporary(path)
    spare.unlink()
    try:
        os.link(path, spare)
    except OSError:  # a file system without hard links
        shutil.copy2(path, spare)
    return spare


def _writer() -> str:
    """This process as the writer of a temporary file: host (dots made underscores) and process id."""
    return f"{socket.gethostname().replace('.', '_')}-{os.getpid()}"


def _remove_orphans(path: Path) -> None:
    """Removes the temporary files beside ``path`` whose writer, a process on this host, is gone
    (one killed mid-write, by SIGKILL or a power cut, leaves its file; a live writer's, or another
    host's on a shared disk, stay)."""
    host = _writer().rpartition("-")[0]
    prefix = f".{path.name}."
    for tmp in path.parent.glob(glob.escape(prefix) + "*"):
        name, _, pid = tmp.name[len(prefix):].split(".", 1)[0].rpartition("-")
        if name == host and pid.isdigit() and not _alive(int(pid)):
            tmp.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's
        return True
    return True


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def write_npz(path: str | Path, **arrays: Any) -> Path:
    """``np.savez`` of ``arrays`` to ``path``, atomically, whatever the path's suffix (given a name,
    numpy would add ``.npz`` to it)."""
    import numpy as np

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)

    return atomic_write(path, write)


def read_npz(path: str | Path) -> dict[str, Any]:
    """The arrays of the ``.npz`` file at ``path`` by name (pickles refused), after checking that
    every ``.npy`` member holds as many bytes as its header's shape and dtype claim, so that a
    damaged header cannot make numpy allocate what the file does not hold. Raises ``ValueError``
    (a damaged member, or a compressed one that does not decompress), ``OSError``, ``EOFError`` or
    ``zipfile.BadZipFile`` for a file that is not a readable ``.npz``; a member that is not ``.npy``
    inside (no magic string) comes back as numpy reads it, not as an array."""
    import zipfile
    import zlib

    import numpy as np

    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                if not info.filename.endswith(".npy"):
                    continue
                with archive.open(info) as member:
                    try:
                        version = np.lib.format.read_magic(member)
                    except ValueError:
                        continue  # not .npy inside: numpy reads it as the bytes it is, which callers refuse
                    read = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
                    if version not in read:
                        raise ValueError(f"member {info.filename}: .npy format {version} is not read here")
                    shape, _, dtype = read[version](member)
                    held = info.file_size - member.tell()
                if dtype.hasobject:
                    raise ValueError(f"member {info.filename} holds Python objects ({dtype}), which are read only by "
                                     "unpickling: save numbers")
                claimed = math.prod(shape) * dtype.itemsize
                if claimed != held:
                    raise ValueError(f"member {info.filename} claims {shape} of {dtype} ({claimed} bytes) and holds "
                                     f"{held} bytes")
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except zlib.error as err:  # a compressed member's data is damaged
        raise ValueError(f"a compressed member does not decompress ({err})") from None


def write_json(path: str | Path, obj: Any) -> Path:
    return write_text(path, json.dumps(obj, indent=2) + "\n")


def withdraw(summary: str | Path, *stale: str) -> None:
    """Removes a folder's summary file before the folder's other files are rewritten (a run that
    stops half-way then leaves no summary beside files of two runs); the run writes it last. With
    ``stale``, glob patterns relative to the summary's folder, also the per-view files an earlier run
    wrote there, so that a scene with fewer views leaves none of them beside the new summary."""
    summary = Path(summary)
    summary.unlink(missing_ok=True)
    for pattern in stale:
        for old in summary.parent.glob(pattern):
            old.unlink()


LOCK_FILE = ".vdinv.lock"  # in a folder that one command at a time writes into


@contextmanager
def folder_lock(folder: Path, what: str) -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (made if missing) while the block runs; the system
    releases it when the process ends, however it ends. Another process holding it is an
    :class:`InputError` naming the folder: ``what`` (a command) is writing there."""
    import fcntl

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / LOCK_FILE, "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(str(folder), f"another {what} is writing into this folder now: wait until it ends, "
                                          "or give another --out") from None
        yield


def existing_file(path: str | Path) -> Path:
    """``path``, or an :class:`InputError` naming it when it is missing or not a file (checked
    before readers such as OpenEXR's, which print a line of their own for a missing file)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(str(path), "not a file" if p.exists() else "file not found")
    return p


def read_json(path: Path) -> dict | None:
    """The JSON object in ``path``, ``None`` when there is no such file."""
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(str(path), f"not valid JSON ({err})") from None
    if not isinstance(data, dict):
        raise InputError(str(path), f"expected a JSON object, got {type(data).__name__}")
    return data
