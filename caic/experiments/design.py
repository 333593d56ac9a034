"""The controller design of issue 18 around the coordinator: what the CAIC presets' keys
`motion_space` and `static_feedforward` add to each tracking cycle (docs/controller_design.md).

At the desired pose theta_d, from the controller's own chain and its statics model
([[controller.segment]] support_Nm_per_rad, disc_mass_kg, disc_com_m, cross_mass_kg):
- tau = caic_kin_static_torques: the joint torques the cables must give to hold the chain there
  (gravity, the believed support);
- (dT, P) = caic_kin_motion_space(theta_d, tau, preload): P the projector onto the range of J (the
  motion space), dT the minimum-norm tension change in it with J^T (preload + dT) = tau, so dT
  also carries the preloads' own torques away from the straight pose.
P goes to the coordinator as its projector (the AIC sees and gives only P e, P u) and dT as T_ff
(T_nom = preload - P u + dT, whose null-space part is the preload exactly). The arithmetic is the
two C functions' and the coordinator's, composed in caic_ctl's step (statics_ff, projector);
this module gives that step its statics model and holds the study of the design points.
"""
from __future__ import annotations

import math

from caic.kin import Statics


def statics_model(setup) -> list:
    """The controller's statics model, one caic.kin.Statics per [[controller.segment]]."""
    return [Statics(support_Nm_per_rad=s.support_Nm_per_rad or 0.0, disc_mass_kg=s.disc_mass_kg or 0.0,
                    disc_com_m=s.disc_com_m or 0.0, cross_mass_kg=s.cross_mass_kg or 0.0)   # none given: none believed
            for s in setup.config.controller.segment]


# ----- the study of docs/controller_design.md: each design point on its own and all together -----

#: the variants measured: the rig file's preset with the design keys as named, everything else its own
VARIANTS = ("paper", "ki", "motion_space", "static_feedforward", "ki_ff", "all")
#: the integral gain the variants "ki" and "all" use, in the paper's kI units at the preset's output
#: scale (ki_duty_per_N_sample = this x output_scale_duty_per_unit): issue 18's study found 60-150
#: per sample holding, 400 hunting
KI_PER_SAMPLE = 100.0


def variant(setup, name: str, mode: str = "tension", ki_per_sample: float | None = None):
    """The setup with the mode's preset as the variant `name` of VARIANTS asks: "paper" all three
    design keys off (ki_duty_per_N_sample absent), "ki" the integral apart from the scale, the two
    others their key alone, "ki_ff" the integral and the feedforward, "all" the three. The integral: ki_per_sample x the preset's output
    scale, or (None) the preset's own ki_duty_per_N_sample, or without one KI_PER_SAMPLE x it."""
    from dataclasses import replace
    if name not in VARIANTS:
        raise ValueError(f"variant: one of {', '.join(VARIANTS)}, got {name!r}")
    pr = getattr(setup.config.controller, mode)
    if ki_per_sample is not None:
        ki = ki_per_sample * pr.output_scale_duty_per_unit
    else:
        ki = pr.ki_duty_per_N_sample if pr.ki_duty_per_N_sample is not None else (
            KI_PER_SAMPLE * pr.output_scale_duty_per_unit)
    ki = ki if name in ("ki", "ki_ff", "all") else None
    pr = replace(pr, ki_duty_per_N_sample=ki, motion_space=name in ("motion_space", "all"),
                 static_feedforward=name in ("static_feedforward", "ki_ff", "all"))
    c = setup.config
    return replace(setup, config=replace(c, controller=replace(c.controller, **{mode: pr})))


def _job(config: str, mode: str, name: str, level: float, duration: float, path: str,
         ki_per_sample: float | None = None):
    """One run in a worker: (metrics, the run) of variant `name` at model-error level (percent) on
    the path (caic.experiments.sweeps.PATH_NAMES: myrio, board, host, csv, cst), whose drive takes
    its own presets ([controller.velocity] for csv)."""
    from caic.experiments.metrics import metrics
    from caic.experiments.run import simulate
    from caic.experiments.section6 import Scenario, load
    from caic.experiments.sweeps import PATH_NAMES, PATHS, _for_path, _level_error
    setup = _for_path(load(config), PATH_NAMES[path])
    setup = variant(setup, name, mode, ki_per_sample) if mode != "pid" else setup
    run = simulate(setup, Scenario(mode, duration, model_error=_level_error(level)), **PATHS[PATH_NAMES[path]])
    return metrics(run), run


def reseeded(config: str, seed: int, where) -> str:
    """A rig file (written in the folder `where`) extending config with the sensors' noise seed
    [sensors] seed: the same run with another noise, for the share's noise floor."""
    import pathlib
    path = pathlib.Path(where) / f"seed{seed}-{pathlib.Path(config).name}"
    path.write_text(f'extends = "{pathlib.Path(config).resolve()}"\n\n[sensors]\nseed = {int(seed)}\n')
    return str(path)


def _share(run, baseline) -> float:
    """section6.model_error_share, NaN where one of the two runs stopped early (its row says how)."""
    from caic.experiments.metrics import model_error_share
    return model_error_share(run, baseline) if run.count == baseline.count else math.nan


def study(config: str, duration: float, variants=VARIANTS, path: str = "myrio", level: float = 3.0,
          references=("position", "pid"), workers: int = 0, floor_seed: int | None = None,
          ki_per_sample: float | None = None) -> dict:
    """Tension-based CAIC's figures for each variant, and the model error's share at `level`
    percent (section6.model_error_share against the same variant at 0) beside the reference
    modes' share (their presets as the rig file gives them): the share ratio is the reference's
    share over the variant's. With floor_seed, each row's noise floor beside it: the same measure
    between two runs without model error whose sensor noise differs ([sensors] seed)."""
    import tempfile
    import os
    from caic.experiments.sweeps import _run_pool
    grid = [("tension", v, lv) for v in variants for lv in (0.0, level)]
    grid += [(m, "paper", lv) for m in references for lv in (0.0, level)]
    other = reseeded(config, floor_seed, tempfile.mkdtemp(prefix="caic-design-")) if floor_seed is not None else None
    floor = [(m, v, "floor") for m, v, lv in grid if lv == 0.0] if other else []
    res = _run_pool([(_job, (config, m, v, lv, duration, path, ki_per_sample)) for m, v, lv in grid]
                    + [(_job, (other, m, v, 0.0, duration, path, ki_per_sample)) for m, v, _ in floor],
                    workers or os.cpu_count() or 1)
    runs = dict(zip(grid + floor, res))
    share = {(m, v): _share(runs[(m, v, level)][1], runs[(m, v, 0.0)][1]) for m, v, lv in grid if lv == 0.0}
    rows = []
    for m, v, lv in grid:
        if lv != 0.0:
            continue
        mt = runs[(m, v, 0.0)][0]
        row = {"mode": m, "variant": v, "joint_error_max_rad": mt["joint_error_max_rad"],
               "tracking_error_max_m": mt["tracking_error_max_m"],
               "tension_min_N": mt["tension_min_N"], "tension_max_N": mt["tension_max_N"],
               "tension_std_N": mt["tension_std_N"], "aic_output_range_N": mt["aic_output_range_N"],
               "vertex_jump_N": mt["vertex_jump_N"], "constraint_violations": mt["constraint_violations"],
               "supervisor": mt["supervisor"] if isinstance(mt["supervisor"], str) else "fault",
               "ended": mt["ended"],
               "share_N": share[(m, v)],
               "joint_error_at_level_rad": runs[(m, v, level)][0]["joint_error_max_rad"],
               "noise_floor_N": _share(runs[(m, v, "floor")][1], runs[(m, v, 0.0)][1]) if other else None,
               "ended_at_level": runs[(m, v, level)][0]["ended"]}
        if m == "tension":
            for r in references:
                row[f"share_ratio_{r}"] = share[(r, "paper")] / share[(m, v)] if share[(m, v)] else None
        rows.append(row)
    return {"config": config, "duration_s": duration, "path": path, "level_percent": level,
            "ki_per_sample": ki_per_sample, "floor_seed": floor_seed, "rows": rows}


if __name__ == "__main__":   # the command's parsing and printing are the CLI's (caic.cli.design)
    from caic.cli.design import main
    raise SystemExit(main())
