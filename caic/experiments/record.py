"""A run's record: what one experiment recorded (`Run`, on disk as it ran) and its rows read back
as the timeseries.csv columns (`Layout`), a block of rows at a time, so that the metrics, the CSV and
the plots need memory flat in the length of the run."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from caic.kin import CABLES_PER_SEGMENT, segment_cables, segment_joints
from caic.runtime import Recorder, RunEnd
from caic.experiments.section6 import Scenario


class Layout:
    """The timeseries.csv columns of a run, from the recorder's rows: names in the file's order,
    and `columns(rec, block)` for a block of rows (the antagonistic forces computed from the
    plant's Jacobian and tensions where the plant is in this process: `antag`, a function of J
    (k, m, n) and Tt (k, m), firmware_sim.rig.antagonistic_force)."""

    def __init__(self, m: int, nj: int, duty: str = "duty", antag=None):
        self.m, self.nj, self.duty, self.antag = m, nj, duty, antag
        names = ["t"] + [f"theta{j + 1}_d" for j in range(nj)] + [f"theta{j + 1}" for j in range(nj)]
        names += [f"{key}_{i + 1}" for i in range(m) for key in ("ld", "l", "lt", "T", "u", "cmd")]
        names += [f"Tt_{i + 1}" for i in range(m)] + ["antag"]
        if antag is not None and m > CABLES_PER_SEGMENT:
            names += [f"antag_{j + 1}" for j in range(m // CABLES_PER_SEGMENT)]
        self.names = names

    def columns(self, rec: Recorder, block: np.ndarray) -> dict:
        m, nj = self.m, self.nj

        def r(name):
            return rec.field(block, name)
        columns = {"t": r("t")[:, 0]}
        columns.update({f"theta{j + 1}_d": r("theta_d")[:, j] for j in range(nj)})
        columns.update({f"theta{j + 1}": r("theta")[:, j] for j in range(nj)})
        # cmd: the motor's duty: the host's command where the host runs the force loop; where the
        # boards do, the mean duty a board applied over the period before the sample (from the plant
        # in this process; empty against real boards)
        fields = {key: r(key) for key in ("ld", "l", "lt", "T", "u")}
        fields["cmd"] = r(self.duty)
        for i in range(m):
            for key in ("ld", "l", "lt", "T", "u", "cmd"):
                columns[f"{key}_{i + 1}"] = fields[key][:, i]
        Tt = r("Tt")
        for i in range(m):
            columns[f"Tt_{i + 1}"] = Tt[:, i]
        columns["antag"] = np.full(len(block), np.nan)
        if self.antag is not None and len(block):
            J = np.ascontiguousarray(r("J")).reshape(-1, m, nj)
            Tt = np.ascontiguousarray(Tt)
            columns["antag"] = self.antag(J, Tt)
            if m > CABLES_PER_SEGMENT:   # a chain: each segment's own, its cables in the null space of its
                for j in range(m // CABLES_PER_SEGMENT):   # own joints' block of J^T (the other joints held)
                    c = segment_cables(j)
                    columns[f"antag_{j + 1}"] = self.antag(J[:, c, segment_joints(j)], Tt[:, c])
        return columns


PLOT_ROWS = 5000   # a figure draws at most this many rows of a run (every k-th of a longer one)


@dataclass
class Run:
    """One experiment: what it recorded (`record`, on disk as it ran: memory flat in the length
    of the run), read back through `layout` as the timeseries.csv columns; how it ended and the
    figures the runtime and the supervisor gave. `columns` reads every row (short runs, tests);
    the metrics, the CSV and the plots read `chunks` (or every k-th row, `sampled`)."""
    scenario: Scenario
    record: Recorder
    layout: Layout
    wall_s: float
    simulated_s: float
    preload: np.ndarray   # (m,) every cable's preload [N]
    ended: RunEnd = None
    link: dict = None   # the runtime's pacing figures (wall clock), {} in lock-step
    truth: bool = True  # the plant's truth was recorded (in this process)
    stability: dict = None   # the plant's margins at the preloads (firmware_sim.rig.Rig.stability)
    fault: dict = None       # the supervisor's first fault (fault.json), if one latched
    blackbox: tuple = None   # (columns, rows): the supervisor's last cycles (blackbox.csv)
    after_stop: dict = None  # in process: the plant's next second after a supervisor STOP (after_stop)
    ropes_broken: list = None   # in process: the ropes that passed their breaking load (Rig.broken)
    supervised: bool = True  # False: the rig file's supervisor = false, no supervisor ran
    period_s: float = None   # the control period (row k is at t = k period_s)
    target: dict = None      # where the controller ran on a target (processor in the loop): caic.pil's figures

    @property
    def mode(self) -> str:
        return self.scenario.mode

    @property
    def n_cables(self) -> int:
        return self.layout.m

    @property
    def n_joints(self) -> int:
        return self.layout.nj

    @property
    def n_seg(self) -> int:
        return self.layout.m // CABLES_PER_SEGMENT

    @property
    def count(self) -> int:
        """Rows recorded (cycles of the trajectory)."""
        return self.record.count

    def rows(self, a: int = 0, b: int | None = None) -> dict:
        """The columns of rows a..b-1."""
        return self.layout.columns(self.record, self.record.rows(a, b))

    def chunks(self, overlap: int = 0):
        """(a, b, lo, columns) for consecutive row ranges a..b-1, the columns of rows lo.. (the
        range widened by `overlap` rows either side)."""
        for a, b, lo, block in self.record.chunks(overlap=overlap):
            yield a, b, lo, self.layout.columns(self.record, block)

    def flags_of(self, block_rows: np.ndarray) -> np.ndarray:
        return self.record.field(block_rows, "flags").astype(np.uint16)

    @property
    def columns(self) -> dict:
        """Every row's columns (read at once: for short runs; the writers read chunks)."""
        return self.rows(0, self.count)

    @property
    def flags(self) -> np.ndarray:
        """(N, m) monitor flags, every row."""
        return self.record.recorded("flags").astype(np.uint16)

    def sampled(self, most: int = PLOT_ROWS) -> dict:
        """The columns of every k-th row, at most `most` rows (all of a run up to that)."""
        every = max(1, -(-self.count // most))
        if every == 1:
            return self.columns
        rec = self.record
        if every >= rec.chunk_rows:   # a row from each stretch of `every`
            block = np.concatenate([rec.rows(i, i + 1) for i in range(0, self.count, every)])
        else:   # whole chunks, a multiple of `every` rows each, every k-th row kept
            blocks = [block[::every].copy()   # a copy: a view would keep each whole chunk alive
                      for _, _, _, block in rec.chunks(rows=every * (rec.chunk_rows // every))]
            block = np.concatenate(blocks)
        return self.layout.columns(self.record, block)

    def time_base(self) -> tuple:
        """(first t, the step between rows, last t) [s]; (None, None, None) for no rows."""
        if not self.count:
            return None, None, None
        t = self.record.field(self.record.rows(0, 2), "t")[:, 0]
        last = float(self.record.field(self.record.rows(self.count - 1, self.count), "t")[0, 0])
        return float(t[0]), float(t[1] - t[0]) if len(t) > 1 else 0.0, last


def cables(c: dict, key: str, m: int) -> np.ndarray:
    """(rows, m): the columns KEY_1 .. KEY_m of a block's columns c, one per cable."""
    return np.stack([c[f"{key}_{i}"] for i in range(1, m + 1)], axis=1)


def rows_between(run: Run, t_from: float, t_to: float) -> tuple:
    """(first row, columns) of the rows from a little before t_from to a little after t_to (row k
    is at k period_s): a window of a run read alone."""
    dt = run.period_s
    a = max(0, int(math.floor(t_from / dt)) - 2)
    b = min(run.count, int(math.ceil(t_to / dt)) + 3)
    return a, run.rows(a, b)
