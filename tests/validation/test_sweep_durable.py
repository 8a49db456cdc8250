"""A sweep as processes: killed with SIGKILL mid-way and run again, it has every run once with
the values of an uninterrupted sweep; on a real Dask cluster (a scheduler and two workers
started here on 127.0.0.1, on free ports) it gives the table of ``--jobs 1``, also when one
worker is killed in the middle of the sweep."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from eleves_cir.analyses.sweep import journal_path, read_study

from ..circuits import RC_SWEPT
from ..tables import assert_same_study

# long enough a run (0.1-0.3 s) that a kill finds some runs done and some not
NET = ("* an RC step of many steps\n" + RC_SWEPT +
       ".metric q = integral(i)\n.tran step=1u stop=0.3 interval=1m\n")
ARGS = ["--grid", "V=1:12:12", "--metric", "t50=time_to(vc, V/2)"]


def _cmd(*args) -> list[str]:
    return [sys.executable, "-m", "eleves_cir", "sweep", *map(str, args)]


def _env() -> dict:
    env = dict(os.environ)
    here = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join([here, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    d = tmp_path_factory.mktemp("durable")
    p = d / "rc_long.cir"
    p.write_text(NET, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def reference(net, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.parquet"
    _sweep(net, out, "--jobs", "1")
    return read_study(out)[0]


def _records(out: Path) -> int:
    try:
        return sum(1 for ln in journal_path(out).read_text().splitlines()[1:] if ln.endswith("}"))
    except OSError:
        return 0


def _sweep(net: Path, out: Path, *more: str) -> subprocess.CompletedProcess:
    """The sweep of ``net`` (ARGS) to ``out``, run to its end; it succeeds."""
    p = subprocess.run(_cmd(net, *ARGS, "-o", out, *more), env=_env(), capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return p


def _start(net: Path, out: Path, *more: str, session: bool = True) -> subprocess.Popen:
    """The same sweep started (in a session of its own unless ``session`` is False: its group
    can then be signalled as a whole)."""
    return subprocess.Popen(_cmd(net, *ARGS, "-o", out, *more), env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=session)


def _wait_for_records(p: subprocess.Popen, out: Path, n: int, before: str) -> None:
    """Wait until ``n`` runs are in the journal of ``out``; the sweep must still be running."""
    deadline = time.monotonic() + 300
    while _records(out) < n and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert p.poll() is None, f"the sweep ended before {before}"


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_sweep_killed_mid_way_runs_the_rest_and_keeps_each_run_once(net, reference, tmp_path,
                                                                      jobs):
    out = tmp_path / "s.parquet"
    p = _start(net, out, "--jobs", jobs)
    try:
        _wait_for_records(p, out, 3, "it could be killed")
        os.kill(p.pid, signal.SIGKILL)  # the sweep's own process, at whatever it was doing
        p.wait(timeout=30)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)  # its worker processes, if any are left
    done = _records(out)
    assert 3 <= done < 12 and not out.exists()
    again = _sweep(net, out, "--jobs", jobs)
    assert f"({12 - done} run now, {done} from the journal)" in again.stdout
    df = read_study(out)[0]
    assert df["run_id"].is_unique and len(df) == 12
    assert_same_study(df, reference)


# ---------------------------------------------------------------------------------------------
# Dask

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _cluster(tmp_path: Path, workers: int = 2):
    """``dask scheduler`` and ``dask worker`` processes on 127.0.0.1; always stopped."""
    pytest.importorskip("distributed")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []
    env = _env()

    def start(args, name):
        log = open(tmp_path / f"{name}.log", "w")
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", *args], env=env,
                                      stdout=log, stderr=subprocess.STDOUT,
                                      start_new_session=True, cwd=tmp_path))
    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
              "scheduler")
        for k in range(workers):
            start(["worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                   "--host", "127.0.0.1", "--death-timeout", "60"], f"worker{k}")
        from distributed import Client
        deadline = time.monotonic() + 120
        while True:
            try:
                with Client(address, timeout="5s") as c:
                    c.wait_for_workers(workers, timeout=60)
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield address, procs
    finally:
        for p in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
        for p in procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=30)


def test_a_dask_cluster_gives_the_table_of_one_process(net, reference, tmp_path):
    with _cluster(tmp_path) as (address, _):
        out = tmp_path / "d.csv"
        p = _sweep(net, out, "--dask", address)
        assert f"dask: 2 worker(s) at {address}" in p.stderr
    assert_same_study(read_study(out)[0], reference)


def test_a_worker_killed_mid_sweep_loses_no_run(net, reference, tmp_path):
    with _cluster(tmp_path) as (address, procs):
        out = tmp_path / "k.parquet"
        p = _start(net, out, "--dask", address, session=False)
        try:
            _wait_for_records(p, out, 2, "a worker could be killed")
            os.killpg(procs[1].pid, signal.SIGKILL)  # the first worker, its nanny with it
            stdout, stderr = p.communicate(timeout=600)
        finally:
            if p.poll() is None:
                p.kill()
        assert p.returncode == 0, stderr
        assert "(12 run now, 0 from the journal)" in stdout
        # the scheduler saw the worker go (its runs, the one in flight too, went to the other)
        assert "Remove worker" in (tmp_path / "scheduler.log").read_text()
    df = read_study(out)[0]
    assert df["run_id"].is_unique and (df["status"] == "ok").all()
    assert_same_study(df, reference)


def test_a_local_dask_cluster_gives_the_same_table(net, reference, tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "l.parquet"
    p = _sweep(net, out, "--dask", "local", "--jobs", "2")
    assert "dask: 2 worker(s)" in p.stderr and "dashboard" in p.stderr
    assert_same_study(read_study(out)[0], reference)


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_ctrl_c_stops_the_sweep_and_records_no_interrupted_run(net, reference, tmp_path, jobs):
    out = tmp_path / "c.parquet"
    p = _start(net, out, "--jobs", jobs)
    try:
        _wait_for_records(p, out, 2, "it could be interrupted")
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C: the terminal signals the whole group
        _, stderr = p.communicate(timeout=60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, stderr
    assert "interrupted: the finished runs are kept in" in stderr and "Traceback" not in stderr
    text = journal_path(out).read_text()
    assert "interrupted at t" not in text  # the run cut short is not a row
    _sweep(net, out, "--jobs", jobs)
    assert_same_study(read_study(out)[0], reference)


def test_a_worker_process_killed_mid_sweep_loses_no_run(net, reference, tmp_path):
    """--jobs 2: one of the sweep's own worker processes killed; its pool is made again for the
    runs not done, the one it was running included."""
    psutil = pytest.importorskip("psutil")
    out = tmp_path / "w.parquet"
    p = _start(net, out, "--jobs", "2")
    try:
        _wait_for_records(p, out, 2, "a worker could be killed")
        workers = [c for c in psutil.Process(p.pid).children(recursive=True)
                   if "spawn_main" in " ".join(c.cmdline()) and "resource_tracker" not in
                   " ".join(c.cmdline())]
        assert workers, "no worker process found"
        workers[0].kill()
        stdout, stderr = p.communicate(timeout=600)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 0, stderr
    assert "(12 run now, 0 from the journal)" in stdout
    assert_same_study(read_study(out)[0], reference)
