"""Atomic output: files appear whole or not at all, and a killed writer's temporary file goes."""

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from vdinv.io import _writer, atomic_write, file_set, write_text


def test_a_set_of_files_appears_together_or_not_at_all(tmp_path):
    with pytest.raises(RuntimeError), file_set() as stage:
        stage(tmp_path / "a.txt", lambda p: p.write_text("a"))
        raise RuntimeError("stopped half-way")
    assert list(tmp_path.iterdir()) == []
    with file_set() as stage:
        stage(tmp_path / "a.txt", lambda p: p.write_text("a"))
        stage(tmp_path / "b.txt", lambda p: p.write_text("b"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_a_rename_that_fails_puts_back_the_files_the_set_replaced(tmp_path, monkeypatch):
    """A set written over a previous one whose second file the user may not replace: the first
    file is the previous one again, a file new to the set is gone, and nothing else is left."""
    with file_set() as stage:
        stage(tmp_path / "a.txt", lambda p: p.write_text("old a"))
        stage(tmp_path / "b.txt", lambda p: p.write_text("old b"))
    rename = os.replace

    def refuse_b(src, dst):
        if Path(dst).name == "b.txt" and Path(src).name.startswith(".b.txt."):
            raise OSError(errno.EPERM, os.strerror(errno.EPERM))
        return rename(src, dst)

    monkeypatch.setattr(os, "replace", refuse_b)
    with pytest.raises(PermissionError, match="b.txt"), file_set() as stage:
        for name in ("a.txt", "new.txt", "b.txt", "c.txt"):
            stage(tmp_path / name, lambda p, name=name: p.write_text(f"new {name}"))
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {"a.txt": "old a", "b.txt": "old b"}
    monkeypatch.setattr(os, "replace", rename)
    with file_set() as stage:
        stage(tmp_path / "a.txt", lambda p: p.write_text("new a"))
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {"a.txt": "new a", "b.txt": "old b"}


def test_each_file_reaches_the_disk_before_its_rename_and_the_folder_after_the_set(tmp_path, monkeypatch):
    """The order of ``fsync`` and ``os.replace`` calls: each temporary file is synced while it is
    still temporary (it holds the written data then), and the folder once the set is renamed."""
    events = []
    sync, rename = os.fsync, os.replace

    def recorded_sync(fd):
        target = Path(os.readlink(f"/proc/self/fd/{fd}"))
        events.append(("sync", target.name if target != tmp_path else "<folder>", target.is_file() and target.read_text()))
        return sync(fd)

    def recorded_rename(src, dst):
        events.append(("rename", Path(dst).name, None))
        return rename(src, dst)

    monkeypatch.setattr(os, "fsync", recorded_sync)
    monkeypatch.setattr(os, "replace", recorded_rename)
    with file_set() as stage:
        stage(tmp_path / "a.txt", lambda p: p.write_text("a"))
        stage(tmp_path / "b.txt", lambda p: p.write_text("b"))
    kinds = [(kind, name if kind == "rename" or name == "<folder>" else name.split(".")[1], data)
             for kind, name, data in events]
    assert kinds == [("sync", "a", "a"), ("sync", "b", "b"), ("rename", "a.txt", None), ("rename", "b.txt", None),
                     ("sync", "<folder>", False)]


def test_a_file_that_cannot_be_reopened_to_sync_fails_the_set_and_leaves_the_old_files(tmp_path, monkeypatch):
    """A written file that cannot be opened again to be synced (as a write-only file is, but for
    root) is an error: its data are not known to be on the disk, so nothing of the set is renamed.
    Only a folder that cannot be opened (Windows opens none) is skipped."""
    (tmp_path / "a.txt").write_text("old a")
    opener = os.open

    def refusing(path, flags, *args):
        if flags == os.O_RDONLY and Path(path).is_file():
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return opener(path, flags, *args)

    monkeypatch.setattr(os, "open", refusing)
    with pytest.raises(PermissionError):
        with file_set() as stage:
            stage(tmp_path / "a.txt", lambda p: p.write_text("new a"))
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {"a.txt": "old a"}


def test_a_killed_writers_temporary_file_goes_with_the_next_write_of_that_file(tmp_path):
    """A writer killed mid-write (SIGKILL: no cleanup runs) leaves ``.name.<host>-<pid>.*``; the
    next write of the file removes it once that process is gone. A live writer's file, another
    host's (a shared disk) and another file's stay."""
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    dead_pid = int(gone.stdout)
    host = _writer().rpartition("-")[0]
    orphan = tmp_path / f".design.npz.{host}-{dead_pid}.x1y2.npz"
    live = tmp_path / f".design.npz.{host}-{os.getppid()}.a1b2.npz"
    remote = tmp_path / f".design.npz.other_host-{dead_pid}.c3d4.npz"
    other = tmp_path / f".history.json.{host}-{dead_pid}.e5f6.json"
    for path in (orphan, live, remote, other):
        path.write_text("half-written")
    atomic_write(tmp_path / "design.npz", lambda p: p.write_text("whole"))
    assert (tmp_path / "design.npz").read_text() == "whole"
    assert not orphan.exists() and live.exists() and remote.exists() and other.exists()
    write_text(tmp_path / "history.json", "{}")
    assert not other.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["design.npz", "history.json", live.name, remote.name])
