"""Flag values a new user types (issue 22): each wrong one refused in one line naming the flag,
exit 2, never a traceback nor silently taken; the help says what the commands do; the messages and
figures say it on one clock, without -0, without overlapping ticks."""
import argparse
import math

import numpy as np
import pytest

from caic.cli import CAN_LOG_SUFFIXES, _join_signed, build_parser, main
from caic.experiments import plots
from caic.experiments import section6 as s6
from caic.experiments.outputs import cell, fmt_range, write_csv
from caic.experiments.record import Run
from caic.experiments.references import parse_push
from caic.experiments.run import simulate
from caic.experiments.section6 import RIGS


def _walk(parser, path=("caic",)):
    """(command path, action) for every action of every parser and subparser."""
    for action in parser._actions:
        yield path, action
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, (*path, name))


def _help(*words) -> str:
    parser = build_parser()
    for w in words:
        parser = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[w]
    return " ".join(parser.format_help().split())


def test_every_flag_and_command_has_a_help_text():
    missing = [f"{' '.join(p)} {a.option_strings or a.dest}" for p, a in _walk(build_parser())
               if not isinstance(a, argparse._SubParsersAction) and not a.help]
    commands = [f"{' '.join(p)} {c.dest}" for p, a in _walk(build_parser())
                if isinstance(a, argparse._SubParsersAction) for c in a._choices_actions if not c.help]
    assert not missing and not commands, (missing, commands)


def test_the_help_gives_the_fault_matrix_run_and_every_exit_status():
    from caic.experiments.faults import DURATION_S, INJECT_AT_S
    from caic.runtime import EXIT
    assert f"at {INJECT_AT_S:g} s of a {DURATION_S:g} s tension run" in _help("faults")
    epilog = _help()
    for status in {*EXIT.values(), 1}:
        assert f" {status} " in epilog, status
    assert "4 the supervisor" in epilog and "1 a row of 'caic faults' misses" in epilog


def test_can_log_help_names_every_suffix_the_run_accepts(tmp_path):
    from caic.cli.run import check_can_log
    text = _help("run")
    for suffix in CAN_LOG_SUFFIXES:
        check_can_log(str(tmp_path / f"bus{suffix}"))   # accepted
        assert suffix in text, suffix


@pytest.mark.parametrize("argv, needle", [
    (["sim", "rig", "--mode", "tension", "--push", ""], "empty value for --push"),
    (["sim", "rig", "--mode", "tension", "--model-error", ""], "empty value for --model-error"),
    (["sim", "rig", "--mode", "tension", "--impedance-change", ""], "empty value for --impedance-change"),
    (["sim", "rig", "--mode", "tension", "--config", ""], "empty value for --config"),
    (["sim", "rig", "--mode", "tension", "--out", ""], "empty value for --out"),
    (["sim", "rig", "--mode", "tension", "--inject", " "], "empty value for --inject"),
    (["run", "--config", ""], "empty value for --config"),
    (["mjcf", "--config", ""], "empty value for --config"),
    (["mjcf", "--out", " "], "empty value for --out"),
    (["sweep", "gain", "--mode", "pid", "--values", ""], "empty value for --values"),
    (["sweep", "gain", "--mode", "pid", "--jobs", "100000"], "--jobs must be in 0..256"),
])
def test_an_empty_or_unbounded_value_is_refused_by_the_parser(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and needle in err[-1], err[-1]


def test_a_jump_is_refused_at_or_before_the_encoders_zeroing_and_taken_after():
    from firmware_sim.inject import check_after_zeroing, parse
    check_after_zeroing([parse("jump:encoder1,at=0.6", 3)], 0.5)
    check_after_zeroing([parse("stuck:encoder1,at=0.1", 3)], 0.5)   # not an offset: the zeroing keeps it
    with pytest.raises(ValueError, match="at must be > 0.5 s"):
        check_after_zeroing([parse("jump:encoder1,at=0.5", 3)], 0.5)


def test_a_jump_just_after_the_zeroing_reaches_the_controller(tmp_path):
    """The default at=0 was taken in by the zeroing (the same run as none); at=0.01 is not."""
    setup = s6.load(s6.DEFAULT_RIG)
    runs = {f: simulate(setup, s6.Scenario("tension", 1.0, inject=f)) for f in ((), ("jump:encoder1,at=0.01",))}
    plain, jumped = (runs[k].columns["l_1"] for k in runs)
    assert abs(jumped[5] - plain[5]) > 1e-4   # 1000 counts: millimetres of cable


def test_faults_a_link_does_not_have_are_named_for_each_link():
    from firmware_sim.inject import check_link, parse
    faults = {t: parse(t, 3) for t in ("drop:frame", "reset:board1", "gone:bus", "stuck:tension1")}
    allowed = {"direct": {"stuck:tension1"}, "serial": {"stuck:tension1", "drop:frame"},
               "can": {"stuck:tension1", "reset:board1", "gone:bus"}}
    for link, ok in allowed.items():
        for text, f in faults.items():
            if text in ok:
                check_link([f], link, "here")
            else:
                with pytest.raises(ValueError, match=f"--inject '{text}': here, it has no"):
                    check_link([f], link, "here")


@pytest.mark.parametrize("argv, joined", [
    (["--push", "-.2,0"], ["--push=-.2,0"]), (["--push", "-0.2,0"], ["--push=-0.2,0"]),
    (["--levels", "-3,3"], ["--levels=-3,3"]), (["--impedance-change", "-1,1,1"], ["--impedance-change=-1,1,1"]),
    (["--push", "-x"], ["--push", "-x"]), (["--push", "--hold"], ["--push", "--hold"]),
])
def test_a_value_that_begins_with_a_negative_number_is_a_value(argv, joined):
    assert _join_signed(argv) == joined


def test_a_negative_push_beginning_with_a_point_parses():
    args = build_parser().parse_args(_join_signed(["sim", "rig", "--mode", "tension", "--push", "-.2,0"]))
    assert parse_push(args.push) == (-0.2, 0.0, 10.0, 2.0)


def test_a_stiffness_range_without_a_figure_reads_n_a():
    assert fmt_range((None, None)) == "n/a"
    assert fmt_range((250.0, None)) == "250 .. inf" and fmt_range((250.0, 300.0)) == "250 .. 300"


def test_sweep_gain_without_values_runs_the_rig_files_value_and_its_neighbours():
    from caic.experiments import sweeps
    assert build_parser().parse_args(["sweep", "gain", "--mode", "tension"]).values is None
    assert sweeps.default_values(1e-5) == (5e-6, 1e-5, 2e-5, 4e-5)


def test_every_level_is_checked_before_the_first_run(monkeypatch, tmp_path, capsys):
    from caic.experiments import sweeps
    monkeypatch.setattr(sweeps, "model_error", lambda *a, **k: pytest.fail("a run began"))
    assert main(["sweep", "model-error", "--levels", "1,2,60", "--out", str(tmp_path)]) == 2
    assert "--levels: 60" in capsys.readouterr().err


def test_a_stopped_runs_time_has_two_decimals(capsys):
    from caic.cli.sim import report
    report({"ended": {"how": "supervisor", "message": "m", "cycles": 83, "at_s": 0.8300000000000001}}, "rig", ())
    report({"ended": {"how": "interrupted", "message": "m", "cycles": 3, "at_s": None}}, "rig", ())
    err = capsys.readouterr().err
    assert "after 83 cycles, at t = 0.83 s;" in err and "after 3 cycles, during the pretension" in err


def test_late_and_missed_cycles_are_on_the_experiments_clock():
    from caic.cli.run import pacing
    st = {"cycles": 1000, "late_cycles": 1, "missed_cycles": 2, "jitter_ms": {"p99": 0.5},
          "late_at_s": [2.5], "missed_at_s": [9.81, 9.82]}
    line = pacing(st, 3.0)
    assert "late at t = -0.50 s; missed at t = 6.81, 6.82 s" in line and "pretension's end" in line


def _fake_run(columns: dict, m: int = 3) -> Run:
    """A Run whose rows are the given columns (for the writers and the figures, which read a run
    through its rows, chunks and layout)."""
    import types
    from caic.runtime import RunEnd
    n = len(columns["t"])
    nj = sum(1 for k in columns if k.startswith("theta") and k.endswith("_d"))
    record = types.SimpleNamespace(count=n, recorded=lambda name: np.zeros((n, m)))
    layout = types.SimpleNamespace(names=list(columns), m=m, nj=nj)
    run = Run(s6.Scenario("tension", 1.0), record, layout, 1.0, 1.0, np.zeros(m),
                 RunEnd("completed", n, columns["t"][-1]), period_s=0.01)
    run.rows = lambda a=0, b=None: {k: v[a:b] for k, v in columns.items()}
    run.chunks = lambda overlap=0: iter([(0, n, 0, dict(columns))])
    return run


def test_the_csv_files_write_zero_not_minus_zero(tmp_path):
    assert cell(-0.0) == "0" and cell(-1e-12) == "-1e-12" and cell(math.nan) == "nan"
    run = _fake_run({"t": np.array([0.0, 0.01]), "x": np.array([-0.0, -2.5])})
    write_csv(run, tmp_path / "t.csv")
    assert (tmp_path / "t.csv").read_text().splitlines()[1:] == ["0.000,0", "0.010,-2.5"]


def test_a_progress_line_is_ended_before_anything_else(capsys):
    from caic.cli.sweep import bar
    b = bar("sweep x")
    b(1, 3, 0.5)
    b.end()
    b.end()
    b(3, 3, 1.0)
    b.end()
    err = capsys.readouterr().err   # tqdm's bar (issue 21: a library's): each closed by one newline
    assert err.count("\n") == 2 and err.endswith("\n"), repr(err)
    first, last = err.split("\n")[:2]
    assert "1/3" in first.rsplit("\r", 1)[-1] and "3/3" in last.rsplit("\r", 1)[-1], repr(err)


def test_caic_boards_refuses_its_faults_before_it_opens_the_bus(tmp_path, caplog, capsys):
    import gc
    run_file = tmp_path / "run.toml"
    run_file.write_text((RIGS / "run_virtual.toml").read_text().replace(
        'rig = "caic2dof.toml"', f'rig = "{RIGS / "caic2dof.toml"}"') + '\n[[inject]]\nspec = "drop:frame"\n')
    assert main(["boards", "--config", str(run_file), "--out", str(tmp_path / "b")]) == 2
    gc.collect()
    assert "no serial feedback frames" in capsys.readouterr().err
    assert "not properly shut down" not in caplog.text
    assert not (tmp_path / "b").exists()   # a file refused leaves no folder behind
    assert main(["boards", "--config", str(tmp_path / "none.toml"), "--out", str(tmp_path / "c")]) == 2
    assert not (tmp_path / "c").exists() and "none.toml: no such file" in capsys.readouterr().err


def _rig_run(m: int = 3, truth: bool = True, n: int = 50) -> Run:
    t = np.arange(n) * 0.01
    c = {"t": t}
    for j in (1, 2):
        c[f"theta{j}_d"] = 0.1 * np.sin(t + j)
        c[f"theta{j}"] = 0.1 * np.sin(t + j) + 1e-3
    for i in range(1, m + 1):
        c.update({f"ld_{i}": 0.03 + 0.001 * t, f"l_{i}": 0.03 + 0.0011 * t, f"T_{i}": 100 + t, f"u_{i}": t,
                  f"lt_{i}": (0.03 + 0.0012 * t) if truth else np.full(n, np.nan)})
    return _fake_run(c, m)


@pytest.mark.parametrize("truth", [True, False])
def test_panel_c_lists_the_dotted_true_lengths_it_draws(truth, monkeypatch, tmp_path):
    seen = []
    monkeypatch.setattr(plots, "_finish_panels", lambda fig, ax, title, path: seen.append(ax))
    plots.plot(_rig_run(truth=truth), tmp_path / "p.png")
    labels = seen[0][2].get_legend_handles_labels()[1]
    title = seen[0][2].get_title()
    assert ("true, between the discs (dotted)" in labels) == truth == ("dotted" in title), (labels, title)


def test_backbone_x_and_y_are_wide_enough_for_their_tick_labels(monkeypatch, tmp_path):
    """A tall chain bent a little squeezed x and y to a sliver of the height (10 ticks in 45 mm
    beside 300 mm: their labels ran into each other). Millimetres stay alike on every axis (the
    box's aspect is the limits'), x and y at least half the height wide, at most 5 ticks each."""
    import matplotlib.pyplot as plt
    figs = []
    monkeypatch.setattr(plt, "close", figs.append)
    setup = s6.load(RIGS / "snake10.toml")
    chain = setup.chain()
    t = np.arange(600) * 0.01   # eq. (32)'s first 6 s
    theta = np.array([s6.trajectory(setup.config.trajectory, x, n_seg=chain.n_seg)[0] for x in t])
    cols = {"t": t}
    for j in range(1, chain.n_joints + 1):
        cols[f"theta{j}_d"] = cols[f"theta{j}"] = theta[:, j - 1]
    plots.plot_backbone(_fake_run(cols, chain.n_cables), chain, tmp_path / "b.png", "t")
    fig = figs[0]
    fig.canvas.draw()
    ax = fig.axes[0]
    spans = [hi - lo for lo, hi in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    assert min(spans[:2]) >= 0.5 * spans[2] - 1e-9, spans
    assert np.allclose(np.array(ax.get_box_aspect()) / ax.get_box_aspect()[2], np.array(spans) / spans[2])
    for lim, ticks in ((ax.get_xlim(), ax.get_xticks()), (ax.get_ylim(), ax.get_yticks())):
        shown = [x for x in ticks if lim[0] <= x <= lim[1]]
        assert 2 <= len(shown) <= 5, shown
    plt.close(fig)


def test_a_value_the_parser_refuses_is_one_line_naming_the_flag_once(capsys):
    with pytest.raises(SystemExit) as info:
        main(["sim", "rig", "--mode", "tension", "--duration", "-1"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1, err
    assert err.startswith("caic sim rig: error: --duration must be") and err.count("--duration") == 1
    assert "Exit status" in build_parser()._subparsers._group_actions[0].choices["run"].format_help()
    with pytest.raises(SystemExit):   # a huge impedance: refused at the flag, not an overflow in the law
        main(["sim", "rig", "--mode", "tension", "--kbar", "1e308"])
    assert "--kbar must be at most 1e+06" in capsys.readouterr().err


def test_a_run_whose_reader_goes_finishes_and_writes_its_files(tmp_path):
    """`caic sim rig ... | head -1`: the pipe closes after one line; the run still ends as it would."""
    import subprocess
    import sys
    cmd = (f"{sys.executable} -c 'import sys; from caic.cli import main; sys.exit(main())' sim rig --mode "
           f"tension --duration 2 --out {tmp_path} 2>&1 | head -c 10 >/dev/null; exit ${{PIPESTATUS[0]}}")
    r = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert {"timeseries.csv", "metrics.json"} <= {p.name for p in tmp_path.iterdir()}


def test_a_run_refused_after_its_checks_leaves_the_last_runs_files(tmp_path):
    assert main(["sim", "rig", "--mode", "tension", "--duration", "1", "--out", str(tmp_path)]) == 0
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    assert main(["sim", "rig", "--mode", "tension", "--duration", "1", "--io-delay", "1001",
                 "--out", str(tmp_path)]) == 2
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == before
