"""Rig files for tests, written next to the test's tmp_path."""
from caic.experiments.section6 import DEFAULT_RIG, RIGS
from caic.run_file import load_run

#: the drives of cables 1..3 as the in-process CAN run file names them ([link] node_ids): what a
#: test's link and emulated drives are built with
NODE_IDS = tuple(load_run(RIGS / "run_virtual.toml").link.node_ids)


def chain_rig(tmp_path, n: int):
    """A rig file of n segments extending caic2dof.toml (the routing of caic.Chain)."""
    import math
    segs = "".join(f"[[segment]]\ncable_offset_rad = {2 * math.pi * j / (3 * n)!r}\n"
                   f"support_stiffness_Nm_per_rad = {3.0 + 2.0 * (n - j)!r}\n\n" for j in range(n))
    model = "".join(f"[[controller.segment]]\ndisc_radius_m = 0.0335\nhalf_hinge_m = 0.015\n"
                    f"cable_offset_rad = {2 * math.pi * j / (3 * n)!r}\npreload_N = {60.0 - 5.0 * j!r}\n"
                    f"support_Nm_per_rad = {3.0 + 2.0 * (n - j)!r}\ndisc_mass_kg = 0.10\ndisc_com_m = 0.0025\n"
                    f"cross_mass_kg = 0.005\n\n"   # the statics model, as the plant's [[segment]] and [mechanism]
                    for j in range(n))
    path = tmp_path / f"chain{n}.toml"
    path.write_text(f'extends = "{DEFAULT_RIG}"\n\n{segs}{model}[model_error]\ndisc_radius_rel = 0.0\n'
                    f'half_hinge_rel = 0.0\ncable_offset_rad = 0.0\nattachment_offset_m = {[0.0] * (3 * n)}\n'
                    f'\n[supervisor]\nstatics_max_Nm = 0.12\n')   # a chain's, as snake10.toml's
    return path
