"""Topology named once: each segment's cables and joints come from caic_kin.h (caic.kin's
CABLES_PER_SEGMENT, JOINTS_PER_SEGMENT); the layers that load no compiled controller (caic.config)
and the plant (firmware_sim.rig_params: its build) name their own, and these are held equal here."""
from caic import config
from caic._native import lib
from caic import kin
from firmware_sim import rig_params
from rigs import chain_rig


def test_the_controllers_topology_is_the_c_headers():
    assert (kin.CABLES_PER_SEGMENT, kin.JOINTS_PER_SEGMENT) == (lib.CAIC_KIN_CABLES_PER_SEG, lib.CAIC_KIN_JOINTS_PER_SEG)
    assert lib.CAIC_CTL_MAX == lib.CAIC_KIN_CABLES_PER_SEG * lib.CAIC_KIN_MAX_SEG
    assert lib.CAIC_CTL_MAX_JOINTS == lib.CAIC_KIN_JOINTS_PER_SEG * lib.CAIC_KIN_MAX_SEG
    assert config.MAX_SEGMENTS == rig_params.MAX_SEGMENTS == lib.CAIC_KIN_MAX_SEG


def test_the_configuration_and_the_plant_name_the_controllers_topology():
    topology = (kin.CABLES_PER_SEGMENT, kin.JOINTS_PER_SEGMENT)
    assert (config.CABLES_PER_SEGMENT, config.JOINTS_PER_SEGMENT) == topology
    assert (rig_params.CABLES_PER_SEGMENT, rig_params.JOINTS_PER_SEGMENT) == topology


def test_a_chains_sizes_follow_from_the_topology_on_every_side(tmp_path):
    path = chain_rig(tmp_path, 3)
    p, cfg = rig_params.RigParams.from_file(path), config.load_rig(path)
    chain = kin.Chain([kin.Segment(s.disc_radius_m, s.half_hinge_m, s.cable_offset_rad) for s in p.segments])
    assert (chain.n_cables, chain.n_joints) == (3 * kin.CABLES_PER_SEGMENT, 3 * kin.JOINTS_PER_SEGMENT)
    assert (cfg.n_cables, cfg.n_joints) == (p.n_cables, p.n_joints) == (chain.n_cables, chain.n_joints)
    assert [p.cable_segment(c) for c in range(p.n_cables)] == [
        j for j in range(3) for _ in range(kin.segment_cables(j).stop - kin.segment_cables(j).start)]
    assert len(cfg.preloads_N) == chain.n_cables
