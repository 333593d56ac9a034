"""Section V reproduced: the figures of PAPER_NOTES' reference rows, and the CLI's outputs."""
import csv
import json

import pytest

from caic.cli import main
from caic.experiments.section5 import REFERENCE, metrics, simulate


@pytest.fixture(scope="module")
def continuous():
    return metrics(simulate(period=None))


@pytest.fixture(scope="module")
def sampled_10ms():
    return metrics(simulate(period=0.01))


@pytest.mark.parametrize("window", ["1.5-2", "2-3", "3.5-4"])
def test_continuous_law_matches_reference_row_within_20_percent(continuous, window):
    ref = REFERENCE["continuous"][window]
    assert continuous["max_abs_e"][window] == pytest.approx(ref, rel=0.2)


def test_continuous_peak_force_matches_reference_within_20_percent(continuous):
    assert continuous["max_abs_u"] == pytest.approx(REFERENCE["continuous"]["max_abs_u"], rel=0.2)


@pytest.mark.parametrize("window", ["1.5-2", "2-3", "3-3.5", "3.5-4"])
def test_10ms_errors_are_no_worse_than_the_euler_row(sampled_10ms, window):
    assert sampled_10ms["max_abs_e"][window] <= REFERENCE["10ms_euler"][window]


def test_10ms_settles_after_the_load_far_better_than_the_euler_row(sampled_10ms):
    # the Euler row keeps 1.5 mm of error in 3.5-4 s; the trapezoidal estimate does not
    assert sampled_10ms["max_abs_e"]["3.5-4"] < 0.01 * REFERENCE["10ms_euler"]["3.5-4"]


def test_10ms_peak_force_is_within_5_percent_of_the_euler_row(sampled_10ms):
    # The one figure not bettered: the peak falls in the first 50 ms of adaptation, where the
    # 10 ms zero-order hold makes u zig-zag whatever the estimator (see the closing note).
    assert sampled_10ms["max_abs_u"] <= 1.05 * REFERENCE["10ms_euler"]["max_abs_u"]


def test_cli_writes_timeseries_metrics_and_plot(tmp_path, capsys):
    assert main(["sim", "section5", "--duration", "0.5", "--out", str(tmp_path)]) == 0
    with (tmp_path / "timeseries.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "e", "edot", "u", "Fe", "w11", "w12", "w13", "w2"]
    assert len(rows) == 1 + 501 and float(rows[1][1]) == 0.025
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["max_abs_e"]["last_0.5"] == pytest.approx(0.025)
    assert doc["max_abs_e"]["2-3"] is None  # beyond the run
    assert doc["max_abs_u"] > 0
    assert (tmp_path / "section5.png").stat().st_size > 10_000
    assert "wrote" in capsys.readouterr().err


def test_cli_rejects_bad_arguments_naming_the_flag(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["sim", "section5", "--period", "-1", "--out", str(tmp_path)])
    assert "--period" in capsys.readouterr().err
    assert main(["sim", "section5", "--period", "0.00015", "--out", str(tmp_path)]) == 2
    assert "whole number of plant steps" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["sim", "section5", "--period", "0.01", "--continuous"])
