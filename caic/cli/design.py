"""`python -m caic.experiments.design`: the controller-design study's arguments and table
(caic.experiments.design.study)."""
from __future__ import annotations

import math

from caic.experiments.design import KI_PER_SAMPLE, VARIANTS, study


def main(argv=None) -> int:
    """python -m caic.experiments.design --config FILE [--duration S] [--path myrio|board|host|csv|cst]
    [--variants a,b] [--out FILE]: the study's table as JSON (stdout, or --out)."""
    import argparse
    import json
    ap = argparse.ArgumentParser(prog="python -m caic.experiments.design", description=study.__doc__)
    ap.add_argument("--config", required=True)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--path", choices=("myrio", "board", "host", "csv", "cst"), default="myrio",
                    help="the force loop's path, as caic sweep gain --paths (default myrio: the myRIO tick)")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--references", default="position,pid")
    ap.add_argument("--jobs", type=int, default=0)
    ap.add_argument("--ki", type=float, help="the variants' integral gain in kI per sample at the output scale "
                    f"(default: the preset's ki_duty_per_N_sample, or without one {KI_PER_SAMPLE:g})")
    ap.add_argument("--floor-seed", type=int, help="also each row's noise floor: the share between two runs "
                    "without model error, this [sensors] seed against the file's")
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    refs = tuple(x for x in a.references.split(",") if x)
    doc = study(a.config, a.duration, tuple(a.variants.split(",")), a.path, references=refs, workers=a.jobs,
                floor_seed=a.floor_seed, ki_per_sample=a.ki)
    text = json.dumps(doc, indent=1, default=float) + "\n"
    if a.out:
        open(a.out, "w").write(text)
    for r in doc["rows"]:
        print(f"{r['mode']:9s} {r['variant']:19s} joint {r['joint_error_max_rad'] or math.nan:.3g} track "
              f"{r['tracking_error_max_m'] or math.nan:.3g} T {r['tension_min_N']:.1f}-{r['tension_max_N']:.1f} "
              f"std {r['tension_std_N'] or math.nan:.3g} aic {r['aic_output_range_N'] or math.nan:.3g} "
              f"jump {r['vertex_jump_N'] or math.nan:.3g} viol {r['constraint_violations']} {r['supervisor']} "
              f"ended {r['ended']['how'] if r['ended'] else None}/{r['ended_at_level']['how'] if r['ended_at_level'] else None} "
              f"share {r['share_N']:.3g} floor {r['noise_floor_N'] or math.nan:.3g} ratios " + " ".join(f"{k[12:]}={v:.3g}" for k, v in r.items()
                                                              if k.startswith("share_ratio") and v),
              flush=True)
    return 0
