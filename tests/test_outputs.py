"""What a run writes is true and its memory is bounded: the record goes to disk as the run goes
(one chunk in memory however long the run), the metrics read it a block at a time and give the
figures of one block, every file is whole or absent and metrics.json (last) lists them, a run owns
its folder, a stopped comparison run keeps the main run, every null says why, and the plant's
truth file starts each run's rows where that run starts."""
import csv
import json

import numpy as np
import pytest

from caic.cli import main
import caic.cli.sim
from caic.experiments import outputs, references
from caic.experiments import section6 as s6
from caic.experiments.checks import check_room, short_run_note
from caic.experiments.metrics import NO_REASON, json_ready, metrics, null_paths
from caic.experiments.record import Run
from caic.experiments.run import simulate
from caic.runtime import Recorder

SETUP = s6.load(s6.DEFAULT_RIG)


def _doc(folder):
    return json.loads((folder / "metrics.json").read_text(), parse_constant=pytest.fail)


def _rows(path):
    with path.open() as fh:
        return list(csv.DictReader(fh))


# memory flat in the length of the run

def test_the_recorder_holds_one_chunk_however_many_rows_the_run_expects():
    class Out:
        def __init__(self, k):
            self.cmd = np.full(3, float(k))

    short, long = Recorder(10, {"t": 1, "cmd": 3}, chunk_rows=4), Recorder(10 ** 12, {"t": 1, "cmd": 3}, chunk_rows=4)
    assert long.allocated_bytes == 4 * 4 * 8 and short.allocated_bytes == long.allocated_bytes
    for k in range(11):   # two chunks to disk, three rows in memory
        long.observe(k, k * 0.01, None, Out(k))
    assert long.allocated_bytes == 4 * 4 * 8 and long.count == 11
    np.testing.assert_array_equal(long.recorded("cmd")[:, 0], np.arange(11.0))
    np.testing.assert_array_equal(long.recorded("t")[:, 0], np.arange(11) * 0.01)
    np.testing.assert_array_equal(long.rows(3, 6)[:, 1], [3.0, 4.0, 5.0])   # across the disk and memory
    blocks = [(a, b, lo, blk[:, 1].tolist()) for a, b, lo, blk in long.chunks(rows=4, overlap=1)]
    assert blocks[1] == (4, 8, 3, [3.0, 4.0, 5.0, 6.0, 7.0, 8.0])


def test_a_run_recorded_in_many_chunks_gives_the_figures_of_one(monkeypatch):
    """The same 7 s run recorded in one chunk and in 64-row chunks (11 of them, the metrics read
    block by block with the vertex windows across block edges): extremes and counts identical,
    the means and spreads to rounding."""
    sc = s6.Scenario("tension", 7.0)
    one = simulate(SETUP, sc)
    monkeypatch.setattr(Recorder, "CHUNK_ROWS", 64)
    many = simulate(SETUP, sc)
    assert one.record.allocated_bytes > many.record.allocated_bytes == 64 * many.record.width * 8
    a, b = metrics(one), metrics(many)
    for key in ("tracking_error_max_m", "true_length_error_max_m", "joint_error_max_rad", "tension_min_N",
                "tension_max_N", "aic_output_range_N", "constraint_violations", "load_sum_max_N",
                "vertex_count", "duration_s", "tension_per_cable_N"):
        assert a[key] == b[key], key
    assert a["vertex_count"] > 0
    for key in ("tension_std_N", "vertex_jump_N"):
        assert b[key] == pytest.approx(a[key], rel=1e-12), key
    assert b["antagonistic_force_N"] == pytest.approx(a["antagonistic_force_N"], rel=1e-12)
    np.testing.assert_array_equal(one.columns["Tt_2"], many.columns["Tt_2"])


@pytest.mark.parametrize("flag, value", [("--io-delay", "99999999999999999999"), ("--duration", "1e300"),
                                         ("--duration", "1e8")])
def test_what_cannot_be_streamed_is_refused_naming_the_flag(tmp_path, capsys, flag, value):
    argv = ["sim", "rig", "--mode", "tension", "--duration", "2", "--out", str(tmp_path)]
    assert main(argv + [flag, value]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("caic sim rig: error: " + flag)
    assert not (tmp_path / "metrics.json").exists()


def test_a_run_the_disk_cannot_hold_is_refused_naming_duration(tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple
    monkeypatch.setattr(shutil, "disk_usage", lambda p: namedtuple("U", "total used free")(10 ** 9, 0, 10 ** 6))
    with pytest.raises(ValueError, match=r"^duration: a 100 s run writes about .* GB are free there"):
        check_room(SETUP, s6.Scenario("tension", 100.0), tmp_path)


# every file whole or absent; metrics.json last, saying what was written

def test_a_run_interrupted_while_writing_leaves_no_metrics_saying_it_completed(tmp_path, monkeypatch):
    run = simulate(SETUP, s6.Scenario("tension", 1.0))
    doc = metrics(run)

    def interrupted(*args):
        raise KeyboardInterrupt
    monkeypatch.setattr(outputs, "plot", interrupted)
    with pytest.raises(outputs.OutputsInterrupted) as info:
        outputs.write_outputs(run, doc, tmp_path, "test")
    assert info.value.ending.exit_status == 130 and "rig-tension.png" not in info.value.files
    m = _doc(tmp_path)
    assert m["output"]["complete"] is False and m["output"]["exit_status"] == 130
    assert "while writing rig-tension.png" in m["output"]["stopped"]
    assert m["files"] == ["timeseries.csv", "metrics.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "timeseries.csv"]   # no partial file
    assert len(_rows(tmp_path / "timeseries.csv")) == run.count


def test_a_signal_latched_while_a_finished_run_is_written_stops_the_writing_between_files(tmp_path, monkeypatch):
    """The latch raises nothing in the middle of a file: a SIGTERM that comes while timeseries.csv
    is written lets it finish, then stops before the next file, and metrics.json says so. A
    signal the run itself ended on (acknowledged) does not stop its writing."""
    from caic.stop import STOP
    run = simulate(SETUP, s6.Scenario("tension", 1.0))
    doc = metrics(run)
    write_csv = outputs.write_csv

    def signalled_while_writing(r, path):
        write_csv(r, path)
        STOP.how, STOP.count = "terminated", STOP.count + 1   # as the handler does
    monkeypatch.setattr(outputs, "write_csv", signalled_while_writing)
    try:
        with pytest.raises(outputs.OutputsInterrupted) as info:
            outputs.write_outputs(run, doc, tmp_path, "test")
        assert info.value.ending.exit_status == 143
        m = _doc(tmp_path)
        assert m["output"]["complete"] is False and m["files"] == ["timeseries.csv", "metrics.json"]
        STOP.acknowledge()   # the signals so far have ended a run: its files are written whole
        monkeypatch.setattr(outputs, "write_csv", write_csv)
        assert "rig-tension.png" in outputs.write_outputs(run, metrics(run), tmp_path / "again", "test")
    finally:
        STOP.clear()


def test_a_csv_interrupted_half_way_is_not_left_under_its_name(tmp_path, monkeypatch):
    monkeypatch.setattr(Recorder, "CHUNK_ROWS", 16)
    run = simulate(SETUP, s6.Scenario("tension", 1.0))
    chunks = Run.chunks

    def broken(self, overlap=0):
        for k, c in enumerate(chunks(self, overlap)):
            if k == 2:
                raise KeyboardInterrupt
            yield c
    monkeypatch.setattr(Run, "chunks", broken)
    with pytest.raises(KeyboardInterrupt):
        outputs.write_csv(run, tmp_path / "timeseries.csv")
    assert list(tmp_path.iterdir()) == []


def test_a_complete_write_lists_every_file_with_metrics_last(tmp_path):
    run = simulate(SETUP, s6.Scenario("tension", 1.0))
    written = outputs.write_outputs(run, metrics(run), tmp_path, "test")
    m = _doc(tmp_path)
    assert written == m["files"] == ["timeseries.csv", "rig-tension.png", "metrics.json"]
    assert m["output"] == {"complete": True}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(written)


# a run owns its folder

def test_a_rerun_clears_the_last_runs_files_and_leaves_the_users(tmp_path, capsys):
    for name in ("fault.json", "blackbox.csv", "can.asc", "compare.png", "backbone.gif", "rig-pid.png",
                 ".partial-timeseries.csv", "notes.txt"):
        (tmp_path / name).write_text("old")
    (tmp_path / "baseline").mkdir()
    (tmp_path / "baseline" / "timeseries.csv").write_text("old")
    (tmp_path / "extra.dat").write_text("old")   # the last run's metrics.json says it wrote this one
    (tmp_path / "metrics.json").write_text(json.dumps({"files": ["extra.dat", "metrics.json", "../x"]}))
    assert main(["sim", "rig", "--mode", "tension", "--duration", "1", "--out", str(tmp_path)]) == 0
    assert "cleared" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "notes.txt", "rig-tension.png",
                                                         "timeseries.csv"]
    assert (tmp_path / "notes.txt").read_text() == "old"


def test_clearing_a_folder_removes_only_run_files(tmp_path):
    (tmp_path / "mine.csv").write_text("x")
    (tmp_path / "can.blf").write_text("x")
    assert outputs.clear(tmp_path) == ["can.blf"] and [p.name for p in tmp_path.iterdir()] == ["mine.csv"]
    assert outputs.clear(tmp_path / "absent") == []


# a stopped comparison run keeps the main run

@pytest.fixture
def comparison_interrupted(monkeypatch):
    """The second simulate of a process (the comparison run) gets SIGINT after 50 cycles."""
    calls = {"n": 0}
    update = s6.Controlled.update

    def counting(*args, **kw):
        calls["n"] += 1
        return simulate(*args, **kw)

    def ctrl_c_in_the_second(self, t, fb):   # in the tracking (the last cycle's phase), not the pretension
        if calls["n"] >= 2 and self.phase in ("calibrate", "track", "hold") and t >= 0.5:
            raise KeyboardInterrupt
        return update(self, t, fb)
    monkeypatch.setattr(caic.cli.sim, "simulate", counting)   # the run
    monkeypatch.setattr(references, "simulate", counting)     # its comparison runs
    monkeypatch.setattr(s6.Controlled, "update", ctrl_c_in_the_second)


@pytest.mark.parametrize("flags, keys", [(["--baseline"], ["model_error_share_N", "baseline"]),
                                         (["--hold", "--push", "1,0,0.5,0.5"], ["push_response"]),
                                         (["--baseline", "--push", "1,0,0.5,0.5"],
                                          ["model_error_share_N", "baseline", "push_response"])])
def test_an_interrupted_comparison_run_keeps_the_main_run(tmp_path, capsys, comparison_interrupted, flags, keys):
    # 6 s: --baseline's share is taken over t >= 5 s, so a shorter run is refused
    argv = ["sim", "rig", "--mode", "tension", "--duration", "6", "--model-error", "R=+3%", "--out", str(tmp_path)]
    assert main(argv + flags) == 130
    assert "comparison run" in capsys.readouterr().err
    m = _doc(tmp_path)
    assert m["ended"]["how"] == "completed" and m["comparison_stopped"]["how"] == "interrupted"
    assert len(_rows(tmp_path / "timeseries.csv")) == 600
    for key in keys:
        assert m[key] is None and "was stopped" in m["missing"][key]
    assert "compare.png" not in m["files"] and "timeseries.csv" in m["files"]


# every null says why

def _every_null_has_its_reason(m):
    nulls = null_paths(m)
    assert nulls and set(nulls) == set(m["missing"])
    assert NO_REASON not in m["missing"].values(), {k: v for k, v in m["missing"].items() if v == NO_REASON}


@pytest.mark.parametrize("argv", [["--duration", "5"],   # no row at t >= 5 s
                                  ["--duration", "4", "--mode", "pid", "--hold"],
                                  ["--duration", "6", "--push", "0.2,0,1,0.5", "--baseline",
                                   "--model-error", "R=+3%"]])
def test_every_null_in_metrics_json_says_why(tmp_path, argv):
    args = ["sim", "rig", "--out", str(tmp_path)] + argv
    if "--mode" not in argv:
        args += ["--mode", "tension"]
    assert main(args) == 0
    m = _doc(tmp_path)
    _every_null_has_its_reason(m)
    if argv == ["--duration", "5"]:
        assert "t >= 5 s" in m["missing"]["tracking_error_max_m"]
    if "--baseline" in argv:   # the nested document's reasons gathered under the top one's paths
        assert "impedance" in m["missing"]["baseline.impedance_change"]
        # one segment: its antagonistic force is the run's
        assert "the run's" in m["missing"]["segments[0].antagonistic_force_N"]


def test_every_null_of_a_can_run_says_why(tmp_path):
    assert main(["run", "--lockstep", "--mode", "position", "--duration", "1", "--out", str(tmp_path)]) == 0
    m = _doc(tmp_path)
    _every_null_has_its_reason(m)
    assert m["link"]["lockstep"] is True and "t >= 5 s" in m["missing"]["tracking_error_max_m"]


def test_a_null_with_no_reason_is_named_as_such():
    doc = json_ready({"a": None, "b": [{"c": None}], "d": {"e": None, "missing": {"e": "why e"}},
                         "missing": {"b[*].c": "why c"}}, "not finite")
    assert doc["missing"] == {"a": NO_REASON, "b[0].c": "why c", "d.e": "why e"}
    assert "missing" not in doc["d"]


# the plant's truth file: each run's rows start where that run starts

class FakeRig:
    def __init__(self, pretension_s):
        self.time, self.support_until, self.pre = 0.0, pretension_s, pretension_s
        self.sampled = {"theta": np.zeros(2), "lt": np.full(3, 0.1), "Tt": np.full(3, 100.0),
                        "J": np.array([[1.0, 0.0], [-0.5, 0.87], [-0.5, -0.87]]).ravel()}

    def new_run(self):   # what support_for_pretension does to the clock
        self.support_until = self.time + self.pre


def test_the_truth_file_starts_each_runs_rows_where_that_run_starts(tmp_path):
    from firmware_sim.boards_main import TruthLog
    log = TruthLog(tmp_path / "timeseries.csv", 3, 0.01)
    rig = FakeRig(3.0)
    for run, cycles in ((1, 500), (2, 400)):
        if run == 2:
            rig.new_run()
        for _ in range(cycles):
            log(rig, run)
            rig.time += 0.01
    log.close()
    rows = _rows(tmp_path / "timeseries.csv")
    assert len(rows) == 900 and log.rows == 900
    for run, first in ((1, 0), (2, 500)):
        assert rows[first]["run"] == str(run) and rows[first]["sync"] == "0"
        assert float(rows[first]["t"]) == pytest.approx(-3.0)
    assert rows[-1]["sync"] == "399" and float(rows[-1]["t"]) == pytest.approx(0.99)


def test_a_recorder_survives_pickling_with_its_rows():
    """A sweep's worker hands its run back pickled."""
    import pickle

    class Out:
        cmd = np.arange(3.0)
    rec = Recorder(100, {"t": 1, "cmd": 3}, chunk_rows=4)
    for k in range(10):
        rec.observe(k, k * 0.5, None, Out())
    back = pickle.loads(pickle.dumps(rec))
    assert back.count == 10 and back.allocated_bytes == rec.allocated_bytes
    np.testing.assert_array_equal(back.rows(), rec.rows())


@pytest.mark.parametrize("duration, period, note", [(5.0, 0.01, True), (5.0, None, True), (5.005, 0.01, True),
                                                    (5.01, 0.01, False), (6.0, None, False)])
def test_a_run_with_no_row_at_5_s_or_later_is_told_so(duration, period, note):
    """Rows are at k period for k < duration / period: a 5 s run's last is at 4.99 s."""
    assert bool(short_run_note(duration, period)) is note


def test_a_long_runs_figure_reads_every_kth_row():
    class Out:
        def __init__(self, k):
            self.cmd = np.full(3, float(k))
    rec = Recorder(10 ** 6, {"t": 1, "cmd": 3}, chunk_rows=16)
    for k in range(1000):
        rec.observe(k, k * 0.01, None, Out(k))
    run = Run(s6.Scenario("tension"), rec, None, 1.0, 1.0, np.zeros(3))
    run.layout = type("L", (), {"columns": staticmethod(lambda r, block: {"t": block[:, 0], "k": block[:, 1]})})
    for most in (100, 7):   # every 10th row (whole chunks), every 143rd (a row at a time)
        c = run.sampled(most)
        every = -(-1000 // most)
        np.testing.assert_array_equal(c["k"], np.arange(0, 1000, every))
