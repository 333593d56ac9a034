"""What every benchmark writes: its document, with a record of the machine, as
bench/results/NAME.json."""
from __future__ import annotations

import json
import pathlib
import platform

import numpy as np

RESULTS = pathlib.Path(__file__).resolve().parent / "results"


def write(name: str, doc: dict, **versions) -> pathlib.Path:
    """Write doc (plus "machine": processor, Python, numpy and the given versions) and return the
    file's path."""
    machine = {"processor": platform.processor() or platform.machine(),
               "python": platform.python_version(), "numpy": np.__version__, **versions}
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps({"machine": machine, **doc}, indent=2) + "\n")
    return path
