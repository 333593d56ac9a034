"""`caic sweep montecarlo`: the robustness of each mode to the kinematic model errors a real build
has, as a study on Dask (caic.experiments.study).

Each sample draws a model error (the controller's model wrong, the plant true): per segment its
disc radius, half-hinge length and cable offset angle (each segment's parts machined on their own:
ModelError.segments), and an attachment error per cable. Each is normal with sigma = tolerance / 3
(the tolerance read as a 3-sigma band), the tolerances:

- disc radius +-0.3 mm: ISO 2768-1 class m (medium), linear sizes over 30 up to 120 mm (R = 33.5 mm);
- half-hinge length +-0.2 mm: ISO 2768-1 class m, over 6 up to 30 mm (L = 15 mm);
- cable offset angle +-0.5 deg: ISO 2768-1 class m, angular, shorter leg over 10 up to 50 mm;
- attachment +-1 mm per cable: assumption (a cable clamped by hand against a mark).

Other widths come from --widths, inline (R=0.3mm,...) or as a TOML file's [widths] table (R_mm,
L_mm, phi_deg, attach_mm, each with its source in a comment beside it, as the rig files do).

The sample is drawn in this process from NumPy's default_rng([seed, k]) and recorded in its job's
arguments, so a line replays alone. Every mode runs each sample and its baseline (no model error);
each row records the error's share of the antagonistic force against the baseline (sample by
sample), the joint error, the tension extremes, the eq. (36) violations and whether the supervisor
latched a fault (a trip). Sensor errors are not drawn (the plant's sensor models take theirs from
the rig file). Writes runs.jsonl, summary.json (p50, p90, p99, max per mode), montecarlo.png and
each mode's baseline antag trace (traces/MODE_baseline.npy, one value per cycle).
"""
from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from caic.experiments import study
from caic.experiments.metrics import antag_trace, metrics, model_error_share
from caic.experiments.run import simulate
from caic.experiments.scenario import ModelError, Scenario
from caic.experiments.section6 import load

# 3-sigma tolerances (see above): [m], [m], [deg], [m]
TOLERANCES = {"R": 0.3e-3, "L": 0.2e-3, "phi": 0.5, "attach": 1.0e-3}
UNITS = {"R": "mm", "L": "mm", "phi": "deg", "attach": "mm"}
FIGURES = ("model_error_share_N", "joint_error_max_rad", "tension_min_N", "tension_max_N",
           "constraint_violations", "supervisor_trips")


TOML_KEYS = {"R_mm": "R", "L_mm": "L", "phi_deg": "phi", "attach_mm": "attach"}


def parse_widths(text: str | None) -> dict:
    """--widths R=0.3mm,L=0.2mm,phi=0.5deg,attach=1mm (any of them; the rest default), or a TOML
    file's [widths] table (FILE.toml): the 3-sigma tolerances in metres and degrees; ValueError
    naming the flag (and the file's key)."""
    widths = dict(TOLERANCES)
    if text is not None and text.strip().endswith(".toml"):
        return _widths_file(text.strip(), widths)
    for part in (text or "").split(","):
        if not part.strip():
            continue
        key, _, value = part.strip().partition("=")
        unit = UNITS.get(key)
        if unit is None or not value.endswith(unit):
            raise ValueError(f"widths: expected R=..mm, L=..mm, phi=..deg, attach=..mm, got {part!r}")
        try:
            v = float(value[:-len(unit)])
        except ValueError:
            raise ValueError(f"widths: {part!r} is not a number in {unit}") from None
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"widths: {part!r} must be finite and >= 0")
        widths[key] = v * 1e-3 if unit == "mm" else v
    return widths


def _widths_file(path: str, widths: dict) -> dict:
    from caic.schema import ConfigFileError, load_toml
    try:
        doc = load_toml(path)
    except ConfigFileError as exc:
        raise ValueError(f"widths: {exc}") from None
    table = doc.get("widths")
    if not isinstance(table, dict) or set(doc) != {"widths"}:
        raise ValueError(f"widths: {path}: expected one table [widths] with {', '.join(TOML_KEYS)}")
    for key, value in table.items():
        if key not in TOML_KEYS:
            raise ValueError(f"widths: {path}: [widths] {key}: not a width (one of {', '.join(TOML_KEYS)})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ValueError(f"widths: {path}: [widths] {key}: a finite number >= 0, got {value!r}")
        name = TOML_KEYS[key]
        widths[name] = value * 1e-3 if UNITS[name] == "mm" else float(value)
    return widths


def draw(setup, widths: dict, seed: int, k: int) -> dict:
    """Sample k's model error as ModelError's fields: per segment (R_rel, L_rel, phi_rad) against
    that segment's own R and L, and attach [m] per cable, from default_rng([seed, k])."""
    rng = np.random.default_rng([seed, k])
    segs = setup.config.controller.segment
    out = []
    for seg in segs:
        out.append([float(rng.normal(0.0, widths["R"] / 3) / seg.disc_radius_m),
                    float(rng.normal(0.0, widths["L"] / 3) / seg.half_hinge_m),
                    float(math.radians(rng.normal(0.0, widths["phi"] / 3)))])
    return {"segments": out, "attach_m": [float(x) for x in rng.normal(0.0, widths["attach"] / 3, setup.config.n_cables)]}


def _error(fields: dict | None) -> ModelError:
    return ModelError() if fields is None else ModelError(attach_m=tuple(fields["attach_m"]),
                                                          segments=tuple(tuple(g) for g in fields["segments"]))


def _sample_job(config: str, mode: str, duration: float, sample: int, model_error: dict | None,
                baseline=None) -> dict:
    """One sample's run (model_error None: the baseline, whose antag trace goes to its mode's samples)."""
    setup = load(config)
    run = simulate(setup, Scenario(mode, duration, model_error=_error(model_error)))
    m = metrics(run)
    trace = antag_trace(run) if model_error is None else None
    if baseline is None:
        baseline = trace if model_error is None else antag_trace(simulate(setup, Scenario(mode, duration,
                                                                                          model_error=ModelError())))
    row = {"mode": mode, "sample": sample, "model_error": _error(model_error).describe(),
           "model_error_share_N": model_error_share(run, baseline),
           "joint_error_max_rad": m["joint_error_max_rad"], "tension_min_N": m["tension_min_N"],
           "tension_max_N": m["tension_max_N"], "constraint_violations": m["constraint_violations"],
           "supervisor_trips": int(run.fault is not None),
           "supervisor": run.fault["check"] if isinstance(run.fault, dict) and "check" in run.fault else None}
    return {"row": row, "trace": trace}


def jobs(config: str, modes, samples: int, seed: int, duration: float, widths: dict) -> list:
    """Per mode its baseline first (sample -1, no model error), then the samples, each taking it."""
    config = str(pathlib.Path(config).resolve())
    setup = load(config)
    drawn = [draw(setup, widths, seed, k) for k in range(samples)]
    out = []
    for mode in modes:
        for k, fields in [(-1, None), *enumerate(drawn)]:
            key = f"{mode} baseline" if fields is None else f"{mode} sample {k}"
            sc = Scenario(mode, duration, model_error=_error(fields))
            out.append(study.Job(key=key, fn=f"{__name__}:_sample_job",
                                 kwargs={"config": config, "mode": mode, "duration": duration, "sample": k,
                                         "model_error": fields},
                                 scenario={**study.plain(sc), "path": "myRIO tick", "seed_of_draw": [seed, k]},
                                 config=config, needs={} if fields is None else {"baseline": f"{mode} baseline"},
                                 keep=fields is None))   # the baseline's antag to OUT/traces/
    return out


def percentiles(values) -> dict:
    v = np.array([x for x in values if x is not None], dtype=float)
    if not len(v):
        return {"p50": None, "p90": None, "p99": None, "max": None, "n": 0}
    return {"p50": float(np.percentile(v, 50)), "p90": float(np.percentile(v, 90)),
            "p99": float(np.percentile(v, 99)), "max": float(v.max()), "n": int(len(v))}


def summary(rows, modes) -> dict:
    """p50, p90, p99 and max per mode of each figure over the samples (baselines apart)."""
    return {mode: {f: percentiles(r[f] for r in rows if r["mode"] == mode and r["sample"] >= 0) for f in FIGURES}
            for mode in modes}


def montecarlo(config: str, modes, samples: int, seed: int, duration: float, out: pathlib.Path,
               widths: dict | None = None, workers: int = 0, progress=None, **on) -> dict:
    """The study; writes runs.jsonl, summary.json and montecarlo.png, returns summary.json's document."""
    if samples < 1:
        raise ValueError(f"samples: at least 1, got {samples}")
    widths = dict(TOLERANCES) if widths is None else widths
    js = jobs(config, modes, samples, seed, duration, widths)
    outcome = study.run(js, out, workers=workers, progress=progress, **on)
    rows = study.rows(out, js)
    doc = {"config": config, "modes": list(modes), "samples": samples, "seed": seed, "duration_s": duration,
           "tolerances_3sigma": {k: (v * 1e3 if UNITS[k] == "mm" else v) for k, v in widths.items()},
           "tolerance_units": UNITS, "runs": study.RUNS, "jobs_run": outcome["ran"],
           "jobs_skipped": outcome["skipped"],
           "failed": [{k: ln[k] for k in ("key", "scenario", "error")} for ln in outcome["failed"]],
           "summary": summary(rows, modes)}
    (out / "summary.json").write_text(json.dumps(doc, indent=2) + "\n")
    _plot(rows, modes, out / "montecarlo.png")
    return doc


def _plot(rows, modes, path: pathlib.Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for k, mode in enumerate(modes):
        rs = [r for r in rows if r["mode"] == mode and r["sample"] >= 0]
        for a, f in zip(ax, ("model_error_share_N", "joint_error_max_rad")):
            v = np.sort([r[f] for r in rs if r[f] is not None])
            a.plot(v, np.arange(1, len(v) + 1) / max(len(v), 1), drawstyle="steps-post", color=f"C{k}", label=mode)
    ax[0].set_xlabel("antagonistic force caused by the model error [N]")
    ax[1].set_xlabel("max joint error [rad]")
    for a in ax:
        a.set_ylabel("fraction of samples")
        a.grid(True, alpha=0.3)
        a.legend()
    fig.suptitle("Monte Carlo of the kinematic model error (ISO 2768-m tolerances as 3 sigma)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
