"""The paper's experiments as library calls, each composing the laws, a link and (in simulation)
the plant, every cycle through caic.runtime:

- section5: the single actuator of Section V (Fig. 4);
- section6: the 2-DOF rig of Section VI: pretension, calibration, eq. (32), metrics, CSV, plots;
- hardware: the same through the link a run file names (CAN or serial, emulated or not);
- sweeps: grids of Section VI runs over all cores (model error, output stiffness).

Importing this package loads nothing; firmware_sim (and MuJoCo) is loaded only by what simulates.
"""
