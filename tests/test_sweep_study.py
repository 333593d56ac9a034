"""The sweeps as studies on dask.distributed (caic.experiments.study): a real LocalCluster of two
worker processes, and a cluster started with Dask's own `dask scheduler` and `dask worker` on
127.0.0.1. Rows stream to runs.jsonl as each job finishes, --resume runs only the missing ones, a
row replays alone bit for bit, a failing job is reported with its scenario while the rest finish,
and Ctrl-C stops the cluster with the finished rows kept (exit 130). Short runs (6.5 s)."""
import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time

import pytest

from caic.experiments import section6, study, sweeps

CONFIG = str(section6.DEFAULT_RIG)
RIGS = section6.DEFAULT_RIG.parent
MODES, LEVELS, DURATION = ("pid", "position", "tension"), (0.0, 3.0), 6.5   # six jobs
BIN = pathlib.Path(sys.executable).parent


def lines(out: pathlib.Path) -> list:
    return study.read_lines(out / study.RUNS)


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The six-run study on a LocalCluster of two workers, the lines on disk counted at each
    progress call."""
    out = tmp_path_factory.mktemp("local")
    seen = []
    doc = sweeps.model_error(CONFIG, MODES, LEVELS, DURATION, out, workers=2,
                             progress=lambda done, total, _: seen.append((done, total, len(lines(out)))))
    return out, doc, seen


def test_each_row_is_on_disk_when_its_job_finishes(local):
    out, doc, seen = local
    assert seen[0] == (0, 6, 0) and seen[-1][:2] == (6, 6)
    assert all(on_disk == done for done, _, on_disk in seen), seen
    got = lines(out)
    assert len(got) == 6 and len({ln["inputs_sha256"] for ln in got}) == 6
    for ln in got:
        assert ln["seed"] == 1 and ln["fn"] == "caic.experiments.sweeps:_model_error_job"
        assert ln["scenario"]["mode"] == ln["kwargs"]["mode"] and ln["scenario"]["duration"] == DURATION
        assert ln["scenario"]["model_error"]["R_rel"] == pytest.approx(0.01 * ln["kwargs"]["level"])
    # the table is the file's rows, in the study's order
    assert doc["rows"] == study.rows(out, sweeps.model_error_jobs(CONFIG, MODES, LEVELS, DURATION))
    assert json.loads((out / "model-error.json").read_text())["rows"] == doc["rows"]
    assert doc["jobs_run"] == 6 and doc["failed"] == []
    share = {(r["mode"], r["level_percent"]): r["model_error_share_N"] for r in doc["rows"]}
    assert all(share[(m, 0.0)] == 0.0 and share[(m, 3.0)] > 1.0 for m in MODES), share


def test_a_row_replays_alone_bit_for_bit_in_one_process(local):
    """Each line run again here, its baseline run here too (not handed over by Dask): the same
    row, every float to the last bit (JSON's repr round trip)."""
    out, _, _ = local
    for ln in lines(out):
        assert json.dumps(study.replay(ln)) == json.dumps(ln["row"]), ln["key"]


def test_the_share_from_the_baseline_trace_is_the_share_from_the_baseline_run():
    from caic.experiments.metrics import antag_trace, model_error_share
    from caic.experiments.run import simulate
    setup = section6.load(CONFIG)
    run = simulate(setup, sweeps._model_error_scenario("position", 3.0, DURATION))
    base = simulate(setup, sweeps._model_error_scenario("position", 0.0, DURATION))
    assert model_error_share(run, antag_trace(base)) == model_error_share(run, base) > 1.0


def test_a_resumed_study_runs_only_the_missing_jobs_and_gives_the_same_table(local, tmp_path):
    out, doc, _ = local
    got = (out / study.RUNS).read_text().splitlines(keepends=True)
    (tmp_path / study.RUNS).write_text("".join(got[:3]) + got[3][:40])   # killed while writing the fourth
    again = sweeps.model_error(CONFIG, MODES, LEVELS, DURATION, tmp_path, workers=2, resume=True)
    assert (again["jobs_run"], again["jobs_skipped"]) == (3, 3)
    assert again["rows"] == doc["rows"]
    assert len(lines(tmp_path)) == 6
    once_more = sweeps.model_error(CONFIG, MODES, LEVELS, DURATION, tmp_path, workers=2, resume=True)
    assert (once_more["jobs_run"], once_more["rows"]) == (0, doc["rows"])


def test_a_failing_job_is_reported_with_its_scenario_and_the_rest_finish(tmp_path):
    """At 150% the half-hinge length is negative: the controller's chain refuses it in the worker (a ConfigError)
    (the CLI refuses such a level before the study; the library call does not)."""
    reported = []
    doc = sweeps.model_error(CONFIG, ("tension",), (1.0, 150.0), DURATION, tmp_path, workers=2,
                             report=reported.append)
    assert [r["key"] for r in reported] == ["tension L=150%"]
    assert reported[0]["error"].startswith("ConfigError") and "half-hinge" in reported[0]["error"]
    assert reported[0]["scenario"]["model_error"]["L_rel"] == pytest.approx(-1.5)
    assert [f["key"] for f in doc["failed"]] == ["tension L=150%"]
    assert [r["level_percent"] for r in doc["rows"]] == [1.0]
    failed = [ln for ln in lines(tmp_path) if "error" in ln]
    assert len(failed) == 1 and "row" not in failed[0]


def test_a_rig_file_hashes_with_the_file_it_extends_and_takes_its_seed(tmp_path):
    """snake10.toml extends caic2dof.toml: a change there is a change of the snake's inputs."""
    base = tmp_path / "base.toml"
    base.write_text((RIGS / "caic2dof.toml").read_text())
    child = tmp_path / "child.toml"
    child.write_text('extends = "base.toml"\n')
    h, seed = study.config_sha256(str(child)), study.rig_seed(str(child))
    assert seed == 1 and h == study.config_sha256(str(base))
    base.write_text(base.read_text().replace("seed = 1 ", "seed = 2 "))
    assert study.rig_seed(str(child)) == 2 and study.config_sha256(str(child)) != h


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_same_study_on_a_dask_scheduler_and_workers_gives_the_same_rows(local, tmp_path):
    """The README's three commands on loopback: `dask scheduler`, `dask worker`, `caic sweep
    ... --scheduler tcp://127.0.0.1:PORT`."""
    _, doc, _ = local
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    sched = subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                              "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    worker = subprocess.Popen([str(BIN / "dask"), "worker", addr, "--host", "127.0.0.1", "--nworkers", "2",
                               "--nthreads", "1", "--no-dashboard"], cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        from distributed import Client
        with Client(addr, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        out = tmp_path / "o"
        p = subprocess.run([str(BIN / "caic"), "sweep", "model-error", "--mode", "all", "--levels", "0,3",
                            "--duration", str(DURATION), "--scheduler", addr, "--out", str(out)],
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        assert json.loads((out / "model-error.json").read_text())["rows"] == doc["rows"]
        assert len(lines(out)) == 6
    finally:
        for proc in (worker, sched):
            proc.send_signal(signal.SIGINT)
        for proc in (worker, sched):
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_no_scheduler_at_the_address_is_bad_input(tmp_path):
    p = subprocess.run([str(BIN / "caic"), "sweep", "gain", "--mode", "tension", "--values", "1",
                        "--duration", str(DURATION), "--scheduler", f"tcp://127.0.0.1:{free_port()}",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "no Dask scheduler answers" in p.stderr, p.stderr


def group_alive(pgid: int) -> list:
    """The processes of a process group that still run (zombies left out)."""
    alive = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(stat.parent.name))
    return alive


def test_ctrl_c_stops_the_cluster_keeps_the_finished_rows_and_resume_runs_the_rest(tmp_path):
    """Ctrl-C as a terminal sends it: SIGINT to the command's whole process group (its workers
    too). Exit 130, every finished line whole, no process of the group left; --resume then runs
    only what is missing."""
    out = tmp_path / "o"
    VALUES = tuple(float(f"{k * 5e-6:g}") for k in range(1, 9))   # around the tension preset's 1e-5
    argv = [str(BIN / "caic"), "sweep", "gain", "--mode", "tension", "--paths", "myrio",
            "--values", ",".join(f"{v:g}" for v in VALUES), "--duration", "8", "--jobs", "1", "--out", str(out)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 240
    while len(lines(out)) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    kept = lines(out)
    assert 2 <= len(kept) < 8 and all("row" in ln for ln in kept), err
    assert f"keeps the {len(kept)} finished runs" in err
    deadline = time.monotonic() + 30   # the cluster's processes stop with the command (a busy worker
    while group_alive(proc.pid) and time.monotonic() < deadline:   # is killed after Dask's 4 s)
        time.sleep(0.5)
    assert not group_alive(proc.pid)
    p = subprocess.run([*argv, "--resume"], capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr
    n = 8 - len(kept)
    assert f"{n} job{'s' * (n != 1)} run, {len(kept)} already in runs.jsonl" in p.stderr
    doc = json.loads((out / "gain.json").read_text())
    assert [r["value"] for r in doc["rows"]] == list(VALUES)
