"""Truncated logs: ``analyzer report`` warns, ``analyzer recover`` writes an indexed MCAP.

Truncated files are made by cutting a real ``run.mcap`` at several byte offsets and by
SIGKILLing a process that writes a log with the project's RunLogger; every result is
read back with the ``mcap`` library's indexed reader.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from test_cli import analyzer, write_case

from analyzer.errors import AnalyzerError
from analyzer.log import read_run
from analyzer.log.reader import RECORD_ERRORS
from analyzer.log.recover import recover

TESTS = Path(__file__).resolve().parent


def indexed(path: Path):
    """Summary, messages (topic, log time, publish time, data), metadata and attachments."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [
            (ch.topic, m.log_time, m.publish_time, m.data)
            for _, ch, m in reader.iter_messages(log_time_order=False)
        ]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        atts = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
    return summary, msgs, meta, atts


@pytest.fixture(scope="module")
def real_run(tmp_path_factory) -> Path:
    """A real 1 s run (2001 steps, several 1 MiB-of-JSON chunks) of the planar IDV case."""
    tmp = tmp_path_factory.mktemp("real")
    case = write_case(tmp, "recover_src", **{"duration = 0.2": "duration = 1.0"})
    res = analyzer("run", str(case), "--out", str(tmp / "out"), "--quiet", "--no-figures")
    assert res.returncode == 0, res.stderr
    return tmp / "out" / "recover_src" / "run.mcap"


def has_index(path: Path) -> bool:
    """True when the mcap indexed reader finds a summary with chunk indexes."""
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except RECORD_ERRORS:
            return False
    return summary is not None and bool(summary.chunk_indexes)


def cut(src: Path, dst: Path, size: int) -> Path:
    dst.write_bytes(src.read_bytes()[:size])
    return dst


def chunk_messages(path: Path) -> list[tuple[int, int]]:
    """(end offset, message count) of every chunk of a finished file, in file order."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    with open(path, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) == len(summary.chunk_indexes)
    return [
        (
            i.chunk_start_offset + i.chunk_length,
            sum(isinstance(r, Message) for r in breakup_chunk(c)),
        )
        for i, c in zip(summary.chunk_indexes, chunks, strict=True)
    ]


CUTS = {  # where to cut the file, from the end offsets of its chunks (bytes)
    "just after chunk 1": lambda ends, size: ends[0] + 1,
    "inside chunk 2": lambda ends, size: (ends[0] + ends[1]) // 2,
    "just before the end of chunk 2": lambda ends, size: ends[1] - 1,
    "inside the last chunk": lambda ends, size: ends[-1] - 100,
    "after the last chunk": lambda ends, size: ends[-1] + 3,
    "last byte missing": lambda ends, size: size - 1,
}


@pytest.mark.parametrize("where", list(CUTS))
def test_cut_real_run_is_recovered_as_an_indexed_prefix(real_run, tmp_path, where):
    _, msgs, meta, atts = indexed(real_run)
    chunks = chunk_messages(real_run)
    assert len(chunks) >= 3
    size = CUTS[where]([e for e, _ in chunks], real_run.stat().st_size)
    truncated = cut(real_run, tmp_path / "cut.mcap", size)
    out = tmp_path / "recovered.mcap"
    rec = recover(truncated, out)
    if where == "last byte missing":  # the footer is whole: nothing was lost
        assert rec.complete and rec.stopped == "footer"
    else:
        assert not rec.complete and "incomplete" in rec.stopped
    r_summary, r_msgs, r_meta, r_atts = indexed(out)
    assert r_summary is not None and r_summary.chunk_indexes  # indexed
    # every message of every chunk that ends before the cut, bytes and times intact
    assert len(r_msgs) == sum(n for end, n in chunks if end <= size) > 0
    assert r_msgs == msgs[: len(r_msgs)]
    assert rec.message_count == len(r_msgs)
    assert r_meta == meta and r_atts == atts  # case, environment, URDF attachment
    assert list(r_atts) == ["planar3.urdf"]
    run_cut, run_rec = read_run(truncated), read_run(out)
    assert not run_cut.complete and run_rec.complete
    assert run_rec.steps == run_cut.steps > 0
    np.testing.assert_array_equal(run_rec.command, run_cut.command)


def test_recover_of_a_whole_file_copies_everything(real_run, tmp_path):
    out = tmp_path / "copy.mcap"
    rec = recover(real_run, out)
    assert rec.complete and rec.stopped == "footer"
    _, msgs, meta, atts = indexed(real_run)
    _, r_msgs, r_meta, r_atts = indexed(out)
    assert r_msgs == msgs and r_meta == meta and r_atts == atts


@pytest.mark.parametrize("size", [0, 5, 8, 200, 2000])
def test_nothing_recoverable_is_one_line_exit_2(real_run, tmp_path, size):
    truncated = cut(real_run, tmp_path / "head.mcap", size)
    out = tmp_path / "out.mcap"
    res = analyzer("recover", str(truncated), str(out))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert str(truncated) in lines[0] and "nothing to recover" in lines[0]
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["head.mcap"]  # no temp file left


def test_recover_refuses_bad_paths(real_run, tmp_path):
    with pytest.raises(AnalyzerError, match="other than the input"):
        recover(real_run, real_run)
    with pytest.raises(AnalyzerError, match="existing MCAP file"):
        recover(tmp_path / "nope.mcap", tmp_path / "out.mcap")
    with pytest.raises(AnalyzerError, match="existing folder"):
        recover(real_run, tmp_path / "no" / "out.mcap")
    text = tmp_path / "notes.txt"
    text.write_text("not an mcap file at all")
    with pytest.raises(AnalyzerError, match="bad magic"):
        recover(text, tmp_path / "out.mcap")


def test_report_warns_on_truncated_and_cli_recovers(real_run, tmp_path):
    truncated = cut(real_run, tmp_path / "cut.mcap", int(0.6 * real_run.stat().st_size))
    steps = read_run(truncated).steps
    rep = analyzer("report", str(truncated))
    assert rep.returncode == 0, rep.stderr
    warnings = [line for line in rep.stderr.splitlines() if "truncated" in line]
    assert len(warnings) == 1 and f"{steps} complete steps recovered" in warnings[0]
    whole = analyzer("report", str(real_run))
    assert whole.returncode == 0 and "truncated" not in whole.stderr
    out = tmp_path / "recovered.mcap"
    res = analyzer("recover", str(truncated), str(out))
    assert res.returncode == 0, res.stderr
    assert f"({steps} complete steps)" in res.stdout
    again = analyzer("report", str(out))
    assert again.returncode == 0 and "truncated" not in again.stderr
    assert again.stdout == rep.stdout  # same metrics from the recovered file


KILLED_WRITER = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, sys.argv[2])
    from pathlib import Path
    from test_log import log_step, make_logger
    with make_logger(Path(sys.argv[1]), None, chunk_size=4096) as log:
        k = 0
        while True:
            log_step(log, k)
            k += 1
            if k == 2000:
                print("ready", flush=True)
    """
)


def test_sigkilled_writer_log_is_recovered(tmp_path):
    path = tmp_path / "run.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, str(path), str(TESTS)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not has_index(path)
    killed = read_run(path)
    assert not killed.complete and killed.steps >= 1900
    out = tmp_path / "recovered.mcap"
    rec = recover(path, out)
    assert not rec.complete
    summary, msgs, meta, _ = indexed(out)
    assert summary.chunk_indexes and set(meta) == {"analyzer.case", "analyzer.environment"}
    states = [m for m in msgs if m[0] == "/analyzer/state"]
    assert len(states) >= killed.steps
    run = read_run(out)
    assert run.complete and run.steps == killed.steps
    np.testing.assert_allclose(run.t, np.arange(run.steps) * 1e-3, atol=1e-12)


def limited(limit_bytes: int):
    """A preexec_fn that caps the size of any file the child writes (RLIMIT_FSIZE)."""

    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return apply


def test_file_size_limit_names_the_output_file(real_run, tmp_path):
    out = tmp_path / "recovered.mcap"
    res = subprocess.run(
        [sys.executable, "-m", "analyzer.cli", "recover", str(real_run), str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=limited(64 * 1024),
    )
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"analyzer: error: cannot write {out}: File too large"
    ]
    assert not out.exists() and list(tmp_path.iterdir()) == []  # no partial file left
    assert has_index(real_run)  # the input is untouched
