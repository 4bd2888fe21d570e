"""analyzer.fileio: atomic replacement under contention and errors that name the file."""

from __future__ import annotations

import errno
import stat
import subprocess
import sys
import threading

import pytest

from analyzer.fileio import (
    DEFAULT_MODE,
    atomic_write_bytes,
    atomic_write_text,
    atomic_writer,
    naming_file,
    os_error_message,
)


def test_writes_and_replaces_keeping_the_mode(tmp_path):
    path = tmp_path / "REPORT.md"
    atomic_write_text(path, "first\n")
    assert path.read_text() == "first\n"
    assert stat.S_IMODE(path.stat().st_mode) == DEFAULT_MODE
    path.chmod(0o600)
    atomic_write_text(path, "second ü\n")
    assert path.read_text(encoding="utf-8") == "second ü\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["REPORT.md"]  # no temp file left


def test_a_failed_write_leaves_the_target_and_no_temp_file(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text("old")
    with pytest.raises(RuntimeError, match="boom"), atomic_writer(path) as f:
        f.write(b"half of the new")
        raise RuntimeError("boom")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]


def test_missing_folder_is_an_oserror_naming_the_target(tmp_path):
    path = tmp_path / "nowhere" / "REPORT.md"
    with pytest.raises(FileNotFoundError) as info:
        atomic_write_text(path, "x")
    assert str(tmp_path / "nowhere") in os_error_message(info.value)


def test_readers_see_one_whole_version_while_two_threads_write(tmp_path):
    path = tmp_path / "sweep.csv"
    size = 200_000
    versions = {b"A" * size, b"B" * size}
    atomic_write_bytes(path, b"A" * size)
    stop = threading.Event()
    errors: list[BaseException] = []

    def writer(byte: bytes) -> None:
        try:
            for _ in range(40):
                atomic_write_bytes(path, byte * size)
        except BaseException as exc:  # reported below
            errors.append(exc)

    seen: list[bytes] = []

    def reader() -> None:
        while not stop.is_set():
            seen.append(path.read_bytes())

    threads = [threading.Thread(target=writer, args=(b,)) for b in (b"A", b"B")]
    r = threading.Thread(target=reader)
    r.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stop.set()
    r.join()
    assert not errors
    assert len(seen) > 0
    assert all(s in versions for s in seen), "a reader saw a partial or mixed file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.csv"]


def test_os_error_message_names_the_file():
    exc = OSError(errno.EFBIG, "File too large")
    assert os_error_message(exc, "results/x/run.mcap") == (
        "cannot write results/x/run.mcap: File too large"
    )
    assert os_error_message(exc) == "cannot write: File too large"
    named = OSError(errno.EACCES, "Permission denied", "/ro/REPORT.md")
    assert os_error_message(named) == "cannot write /ro/REPORT.md: Permission denied"
    assert os_error_message(named, action="read") == "cannot read /ro/REPORT.md: Permission denied"


def test_naming_file_adds_the_name_only_when_missing(tmp_path):
    with pytest.raises(OSError) as info, naming_file(tmp_path / "out.bin"):
        raise OSError(errno.ENOSPC, "No space left on device")
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(tmp_path / "out.bin")
    with pytest.raises(OSError) as info, naming_file(tmp_path / "out.bin"):
        raise OSError(errno.ENOENT, "No such file or directory", "/other")
    assert info.value.filename == "/other"


FSIZE_SCRIPT = """
import resource, sys
from pathlib import Path
from analyzer.fileio import atomic_write_bytes, os_error_message
resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))
try:
    atomic_write_bytes(Path(sys.argv[1]), b"x" * 100_000)
except OSError as exc:
    print(os_error_message(exc))
    sys.exit(2)
"""


def test_file_size_limit_names_the_file_and_keeps_the_old_one(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text("old")
    res = subprocess.run(
        [sys.executable, "-c", FSIZE_SCRIPT, str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2, res.stderr
    assert res.stdout.strip() == f"cannot write {path}: File too large"
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]
