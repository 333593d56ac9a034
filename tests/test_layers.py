"""The direction of dependencies, from the imports themselves: the protocol and the emulated boards
never load the controller; the controller never loads the plant; a run against real boards never
loads firmware_sim or MuJoCo. Each check runs in a fresh interpreter."""
import json
import subprocess
import sys

import pytest

CONTROLLER = ("caic.aic", "caic.coord", "caic.kin", "caic.pid", "caic._caic")
PLANT = ("firmware_sim", "mujoco")


def loaded_after(code: str) -> set:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json\n"
                          "print(json.dumps(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True).stdout
    return set(json.loads(out.splitlines()[-1]))


@pytest.mark.parametrize("module", ["caic.protocol.cia402", "caic.protocol.frame", "caic.drivers",
                                    "caic.drivers.can402", "caic.drivers.serial_link", "caic.schema",
                                    "caic.config"])
def test_the_wire_and_the_configuration_do_not_load_the_controller_or_the_plant(module):
    mods = loaded_after(f"import {module}")
    assert not mods & set(CONTROLLER), mods & set(CONTROLLER)
    assert not mods & set(PLANT), mods & set(PLANT)


def test_importing_every_emulated_board_and_plant_module_does_not_load_the_controller():
    mods = loaded_after("import importlib, pkgutil, firmware_sim\n"
                        "for m in pkgutil.iter_modules(firmware_sim.__path__):\n"
                        "    importlib.import_module(f'firmware_sim.{m.name}')")
    assert "firmware_sim.boards" in mods and "firmware_sim.boards_main" in mods
    assert not mods & set(CONTROLLER), mods & set(CONTROLLER)


@pytest.mark.parametrize("module", ["caic", "caic.aic", "caic.coord", "caic.kin", "caic.pid",
                                    "caic.runtime", "caic.experiments.section6",
                                    "caic.experiments.hardware", "caic.cli", "caic.cli.run"])
def test_the_controller_and_the_library_do_not_load_the_plant(module):
    mods = loaded_after(f"import {module}\nfrom caic import AIC, CAIC, Chain")
    assert "caic.aic" in mods   # (the names did load the controller)
    assert not mods & set(PLANT), mods & set(PLANT)


def test_a_run_against_real_boards_never_imports_firmware_sim(tmp_path):
    """caic run with emulate = false on a bus with no drives: bring-up fails (exit 3) without
    the plant ever loaded."""
    from test_can import _run_file
    run_file = _run_file(tmp_path / "real.toml", 'interface = "virtual"\nchannel = "nobody-here"')
    code = ("import sys\nfrom caic.cli import main\n"
            f"status = main(['run', '--config', {str(run_file)!r}, '--lockstep', '--duration', '1', "
            f"'--out', {str(tmp_path / 'o')!r}])\n"
            "assert status == 3, status")
    mods = loaded_after(code)
    assert "caic.drivers.can402" in mods and "caic.coord" in mods
    assert not mods & set(PLANT), mods & set(PLANT)
