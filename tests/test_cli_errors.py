"""Bad input as a new user types it (issue 12's list): each a one-line error and its exit status,
never a traceback or a flood."""
import pytest

from caic.cli import main
from caic.experiments.section6 import RIGS


@pytest.mark.parametrize("argv, status, needle", [
    (["sim", "rig", "--mode", "pid", "--kbar", "10", "--duration", "1"], 2, "pid mode has no impedance"),
    (["sim", "rig", "--mode", "tension", "--duration", "0.001"], 2, "shorter than one control period"),
    (["sim", "rig", "--mode", "tension", "--model-error", "a1=1e6mm"], 2, "attachment offset within"),
    (["sim", "rig", "--mode", "tension", "--model-error", "phi=+400deg"], 2, "within +-60 deg"),
    (["sim", "rig", "--mode", "tension", "--model-error", "R=+1000%"], 2, "within +-50%"),
    (["sim", "section5", "--duration", "1e9"], 2, "at most 2e+07"),
    (["sim", "section5", "--period", "5", "--duration", "1"], 2, "not shorter than the run"),
    (["sweep", "model-error", "--levels", "-3,3"], 2, "--levels"),
    (["hub", "--host", "0.0.0.0"], 2, "not a loopback address"),
    (["run", "--lockstep", "--duration", "1", "--can-log", "x.mf4"], 2, ".mf4 needs"),
    (["run", "--lockstep", "--duration", "1", "--can-log", "x"], 2, "the suffix names the format"),
    (["boards", "--config", str(RIGS / "run_hub.toml")], 3, "cannot reach the socketcand server"),
])
def test_bad_input_is_one_line_and_its_status(argv, status, needle, tmp_path, capsys):
    assert main([*argv, *(["--out", str(tmp_path / "o")] if argv[0] in ("sim", "run", "sweep") else [])]) == status
    err = capsys.readouterr().err.strip().splitlines()
    assert needle in err[-1] and not any("Traceback" in line for line in err) and len(err) <= 3


def test_a_caic_table_with_kbar_alone_keeps_the_presets_dbar(tmp_path):
    from caic.experiments.section6 import DEFAULT_RIG, Scenario, law, load
    rig = tmp_path / "rig.toml"
    rig.write_text(f'extends = "{DEFAULT_RIG}"\n\n[caic]\nKbar = 50.0\n')
    setup = load(rig)
    ctl = law(setup, Scenario("position", 6.0), setup.chain())
    assert ctl._cfg.aic.Kbar == 50.0 and ctl._cfg.aic.Dbar == setup.config.controller.position.Dbar


def test_when_the_hub_stops_caic_boards_says_so_in_one_line(tmp_path):
    """Issue 12: python-can's reader and heartbeat threads used to print about ten tracebacks
    before the clean line; now the bus failure is one line and the exit status 3."""
    import re
    import subprocess
    import sys
    import time
    caic = [sys.executable, "-c", "import sys; from caic.cli import main; sys.exit(main())"]
    hub = subprocess.Popen([*caic, "hub", "--port", "0"], stderr=subprocess.PIPE, text=True)
    try:
        found = None
        while found is None:   # the hub says where it listens
            line = hub.stderr.readline()
            assert line, "the hub ended before it listened"
            found = re.search(r"socketcand protocol on [\d.]+:(\d+)", line)
        port = int(found.group(1))
        run_file = tmp_path / "run.toml"
        run_file.write_text((RIGS / "run_hub.toml").read_text()
                            .replace('rig = "caic2dof.toml"', f'rig = "{RIGS / "caic2dof.toml"}"')
                            .replace("port = 29536", f"port = {port}"))
        boards = subprocess.Popen([*caic, "boards", "--config", str(run_file), "--out", str(tmp_path / "b")],
                                  stderr=subprocess.PIPE, text=True)
        first = boards.stderr.readline()   # connected to the hub: "boards: drives ... waiting for the master"
        assert "waiting for the master" in first, first
        time.sleep(0.5)
        hub.terminate()   # the hub resets its connections as it stops (an orderly close would read as no frame)
        _, err = boards.communicate(timeout=30)
        err = first + err
        assert boards.returncode == 3, err
        assert "Traceback" not in err and "the CAN bus failed" in err and len(err.strip().splitlines()) <= 4
    finally:
        hub.kill()
