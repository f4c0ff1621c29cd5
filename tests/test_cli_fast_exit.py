"""The CLI's fast exit (``cli.run`` → ``fast_exit`` after ``plan``) loses nothing: atexit handlers
run, buffered output is flushed, a live non-daemon thread still gets a normal exit, and a fresh
``plan`` process leaves complete files and no open writable file behind."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import textwrap

import pytest

FAST_EXIT_PROBE = textwrap.dedent("""
    import atexit, sys, tempfile, threading, time, weakref
    from pathlib import Path
    from gcs_planner.service.cli import fast_exit
    out = Path(sys.argv[1])
    tmp = tempfile.TemporaryDirectory()   # cleaned by a weakref.finalize at exit
    Path(out, "tmpdir").write_text(tmp.name)
    atexit.register(lambda: Path(out, "atexit").write_text("ran"))
    if sys.argv[2] == "thread":
        def late():
            time.sleep(0.3)
            Path(out, "thread").write_text("done")
        threading.Thread(target=late).start()
    sys.stdout.write("no newline, still buffered")
    sys.stderr.write("err tail")
    fast_exit(7)
""")


@pytest.mark.parametrize("mode", ["plain", "thread"])
def test_fast_exit_runs_atexit_flushes_and_keeps_the_code(tmp_path, repo_dir, mode):
    proc = subprocess.run([sys.executable, "-c", FAST_EXIT_PROBE, str(tmp_path), mode],
                          capture_output=True, text=True, cwd=repo_dir, timeout=120)
    assert proc.returncode == 7
    assert proc.stdout == "no newline, still buffered"
    assert proc.stderr.endswith("err tail")
    assert (tmp_path / "atexit").read_text() == "ran"
    from pathlib import Path

    assert not Path((tmp_path / "tmpdir").read_text()).exists()  # finalizer ran
    if mode == "thread":  # a non-daemon thread is waited for, as by a normal exit
        assert (tmp_path / "thread").read_text() == "done"


OPEN_FILES_PROBE = textwrap.dedent("""
    import gc, io, json, sys
    from gcs_planner.service.cli import main
    code = main(sys.argv[1:])
    std = {id(s) for s in (sys.stdout, sys.stderr, sys.stdin, sys.__stdout__, sys.__stderr__,
                           sys.__stdin__)}
    left = []
    for o in gc.get_objects():
        if isinstance(o, io.IOBase) and id(o) not in std and not o.closed:
            try:
                writable, fd = o.writable(), o.fileno()
            except (ValueError, OSError):
                continue
            if writable and fd > 2:  # the standard streams' own layers are flushed by fast_exit
                left.append(repr(o))
    print("OPEN " + json.dumps({"code": code, "left": left}))
""")


@pytest.mark.parametrize("method", ["seed", "optimal"])
def test_plan_leaves_no_open_writable_file(tmp_path, repo_dir, method):
    """What fast_exit skips (object teardown) would only matter for a file still open: none is."""
    argv = ["plan", "--preset", "chicago-paper", "--method", method, "--quiet", "--figures",
            "wait", "--out", str(tmp_path / "out")]
    proc = subprocess.run([sys.executable, "-c", OPEN_FILES_PROBE, *argv], capture_output=True,
                          text=True, cwd=repo_dir, timeout=900)
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("OPEN "))
    got = json.loads(line.removeprefix("OPEN "))
    assert got["code"] == 0, proc.stderr[-2000:]
    assert got["left"] == []


def test_fresh_plan_process_writes_complete_files(tmp_path, repo_dir):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "gcs_planner", "plan", "--preset", "chicago-paper",
                           "--method", "seed", "--figures", "wait", "--out", str(out)],
                          capture_output=True, text=True, cwd=repo_dir, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "files" in proc.stdout  # the summary's last lines reached the pipe
    plan = json.loads((out / "plan.json").read_text())
    rows = list(csv.reader((out / "trajectory.csv").open()))
    assert len(rows) > 10 and len(rows[-1]) == len(rows[0])
    assert (out / "trajectory.csv").read_bytes().endswith(b"\n")
    json.loads((out / "mission.plan").read_text())
    for name in ("plan.png", "states.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plan  # parsed
