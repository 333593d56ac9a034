"""The figures of a run: rig-MODE.png (the panels of Figs. 7-9), for a chain of segments
backbone.png, segments.png and backbone.gif, and compare.png (a run beside its reference runs).
matplotlib is loaded by the call that draws, not by importing this module."""
from __future__ import annotations

import pathlib

import numpy as np

from caic import Chain
from caic.kin import CABLES_PER_SEGMENT as CPS, JOINTS_PER_SEGMENT as JPS, segment_cables, segment_joints
from caic.experiments.record import Run, cables


def plot(run: Run, path: pathlib.Path, title: str | None = None) -> None:
    """Panels in the style of Figs. 7-9: joints, cable lengths, length errors, tensions, AIC output.
    Legends sit right of the panels, so they never cover the data; panel (c) is scaled to the
    errors (at least +-0.5 mm) with the 0.1 mm band shaded."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = run.sampled()
    t = c["t"]
    m = run.n_cables
    panels = 5 if run.mode != "pid" else 4
    fig, ax = plt.subplots(panels, 1, figsize=(11, 2.6 * panels), sharex=True)
    chain = m > CPS   # a chain: one colour and one legend entry per segment, not per cable
    for j in range(1, run.n_joints + 1):
        col = f"C{((j - 1) // JPS) % 10}" if chain else f"C{j - 1}"
        named = not chain or (j - 1) % JPS == 0
        ax[0].plot(t, np.degrees(c[f"theta{j}_d"]), "--", color=col,
                   label=(f"segment {(j - 1) // JPS + 1} desired" if chain else f"theta{j} desired") if named else None)
        ax[0].plot(t, np.degrees(c[f"theta{j}"]), color=col, alpha=0.7,
                   label=(f"segment {(j - 1) // JPS + 1}" if chain else f"theta{j}") if named else None)
    ax[0].set_ylabel("joint [deg]")
    ax[0].set_title("(a) joint space trajectory, eq. (32)" + ("" if run.truth else
                    ": true angles only in the plant's process"))
    errors = [0.5]
    for i in range(1, m + 1):
        e = (c[f"l_{i}"] - c[f"ld_{i}"]) * 1e3
        et = (c[f"lt_{i}"] - c[f"ld_{i}"]) * 1e3
        errors += [np.nanmax(np.abs(x)) for x in (e, et) if np.isfinite(x).any()]
        col = f"C{((i - 1) // CPS) % 10}" if chain else f"C{i - 1}"
        name = (f"segment {(i - 1) // CPS + 1}" if (i - 1) % CPS == 0 else None) if chain else f"cable {i}"
        ax[1].plot(t, c[f"ld_{i}"] * 1e3, color=col, label=name)
        ax[2].plot(t, e, color=col, label=name if chain else f"cable {i} (encoder)")
        ax[2].plot(t, et, ":", color=col, alpha=0.7)
        ax[3].plot(t, c[f"T_{i}"], color=col, label=name)
        if run.mode != "pid":
            ax[4].plot(t, c[f"u_{i}"], color=col, label=name)
    ax[1].set_ylabel("l_d [mm]")
    ax[1].set_title("(b) actuation space trajectory, eq. (33)")
    ax[2].set_ylabel("l - l_d [mm]")
    lim = 1.1 * max(errors)
    ax[2].set_ylim(-lim, lim)
    truth = any(np.isfinite(c[f"lt_{i}"]).any() for i in range(1, m + 1))
    if truth:   # the dotted lines' own legend entry (one for all cables: their colours are above)
        ax[2].plot([], [], ":", color="0.3", label="true, between the discs (dotted)")
    ax[2].axhspan(-0.1, 0.1, color="g", alpha=0.15, label="+-0.1 mm")
    ax[2].set_title("(c) length errors: encoder (solid)" + (", true between the discs (dotted)" if truth else
                    "; the true lengths only in the plant's process") + "; +-0.1 mm band")
    ax[3].set_ylabel("T [N]")
    ax[3].set_title("(d) measured cable tensions")
    if run.mode != "pid":
        ax[4].set_ylabel("u [N]")
        ax[4].set_title("(e) AIC outputs u, eq. (13)")
    ax[-1].set_xlabel("t [s]")
    ended = "" if run.ended is None or run.ended.how == "completed" else \
        f" (stopped: {run.ended.how} at t = {run.ended.t_s if run.ended.t_s is not None else 0:.2f} s)"
    _finish_panels(fig, ax, (title or f"Section VI, {run.mode} mode") + ended, path)


def _finish_panels(fig, ax, title: str, path) -> None:
    """Every figure of stacked panels ends alike: grids, legends right of the panels (never over
    the data), the title, written at 100 dpi and closed."""
    import matplotlib.pyplot as plt
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
    fig.suptitle(title, wrap=True)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _angles(run: Run, suffix: str, c: dict | None = None) -> np.ndarray:
    c = run.sampled() if c is None else c
    return np.stack([c[f"theta{j}{suffix}"] for j in range(1, run.n_joints + 1)], axis=1)


def _backbone(chain: Chain, theta) -> np.ndarray:
    """The base's centre and every disc's, (n_seg + 1, 3) [m]."""
    return np.vstack([np.zeros(3), chain.disc_poses(theta)[:, :3, 3]])


def plot_backbone(run: Run, chain: Chain, path: pathlib.Path, title: str, instants: int = 6) -> None:
    """A chain's backbone in 3D at a few instants, desired (dashed) and true (solid, where the
    plant's truth was recorded): the disc centres from the controller's kinematic model."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator
    c = run.sampled()
    t, want, true = c["t"], _angles(run, "_d", c), _angles(run, "", c)
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    drawn = []
    for k, i in enumerate(np.linspace(0, len(t) - 1, instants).astype(int)):
        d = _backbone(chain, want[i]) * 1e3
        ax.plot(d[:, 0], d[:, 1], d[:, 2], "--", color=f"C{k}", label=f"t = {t[i]:.1f} s desired")
        drawn.append(d)
        if np.isfinite(true[i]).all():
            b = _backbone(chain, true[i]) * 1e3
            ax.plot(b[:, 0], b[:, 1], b[:, 2], "o-", ms=3, color=f"C{k}", label=f"t = {t[i]:.1f} s true")
            drawn.append(b)
    ax.set_xlabel("x [mm]", labelpad=8)
    ax.set_ylabel("y [mm]", labelpad=8)
    ax.set_zlabel("z [mm]", labelpad=8)
    # millimetres alike on every axis (the bend as it is), x and y at least half the height wide
    # so that a tall, slightly bent chain does not squeeze their ticks into each other
    lo, hi = np.vstack(drawn).min(axis=0), np.vstack(drawn).max(axis=0)
    height = max(hi[2] - lo[2], 1.0)
    half = max(hi[0] - lo[0], hi[1] - lo[1], 0.5 * height) / 2
    ax.set_xlim((lo[0] + hi[0]) / 2 - half, (lo[0] + hi[0]) / 2 + half)
    ax.set_ylim((lo[1] + hi[1]) / 2 - half, (lo[1] + hi[1]) / 2 + half)
    ax.set_zlim(lo[2], lo[2] + height)
    ax.set_box_aspect((2 * half, 2 * half, height))
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"{title}: the backbone (disc centres)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_segments(run: Run, path: pathlib.Path, title: str) -> None:
    """Per segment: its joint error (the larger of its two joints) and its three cables' true
    tension envelope over the run."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    c = run.sampled()
    t = c["t"]
    err = np.abs(_angles(run, "", c) - _angles(run, "_d", c))
    tt = cables(c, "Tt", run.n_cables)
    fig, ax = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for j in range(run.n_seg):
        col = f"C{j % 10}"
        ax[0].plot(t, np.degrees(err[:, segment_joints(j)].max(axis=1)), color=col, label=f"segment {j + 1}")
        seg = tt[:, segment_cables(j)]
        ax[1].fill_between(t, seg.min(axis=1), seg.max(axis=1), color=col, alpha=0.35, label=f"segment {j + 1}")
    ax[0].set_ylabel("joint error [deg]")
    ax[0].set_title("per segment: the larger joint error")
    ax[1].set_ylabel("true tension [N]")
    ax[1].set_title("per segment: the envelope of its three cables' true tensions")
    ax[1].set_xlabel("t [s]")
    _finish_panels(fig, ax, title, path)


def animate_backbone(run: Run, chain: Chain, path: pathlib.Path, title: str, frames: int = 60) -> None:
    """An animated GIF of the backbone over the run (matplotlib's Pillow writer), desired dashed,
    true solid."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    c = run.sampled()
    t, want, true = c["t"], _angles(run, "_d", c), _angles(run, "", c)
    idx = np.linspace(0, len(t) - 1, min(frames, len(t))).astype(int)
    pts = [(_backbone(chain, want[i]) * 1e3, _backbone(chain, true[i]) * 1e3 if np.isfinite(true[i]).all() else None)
           for i in idx]
    reach = max(float(np.abs(np.vstack([p for pair in pts for p in pair if p is not None])).max()), 1.0)
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    (ld,) = ax.plot([], [], [], "--", color="0.4", label="desired")
    (lt,) = ax.plot([], [], [], "o-", ms=3, color="C3", label="true")
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_zlim(0, reach)
    ax.set_box_aspect((2, 2, 1))
    ax.legend(fontsize=7, loc="upper left")

    def frame(k):
        d, b = pts[k]
        ld.set_data_3d(d[:, 0], d[:, 1], d[:, 2])
        if b is not None:
            lt.set_data_3d(b[:, 0], b[:, 1], b[:, 2])
        ax.set_title(f"{title}\nt = {t[idx[k]]:.1f} s", fontsize=8)
        return ld, lt
    FuncAnimation(fig, frame, frames=len(pts), blit=False).save(str(path), writer=PillowWriter(fps=10))
    plt.close(fig)


def plot_compare(runs: dict, path: pathlib.Path, title: str) -> None:
    """Runs side by side (name -> Run): antagonistic force, tensions, joint errors."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True)
    styles = ["-", "--", ":", "-."]
    for k, (name, run) in enumerate(runs.items()):
        c = run.sampled()
        ax[0].plot(c["t"], c["antag"], styles[k % 4], color="k", label=name)
        for i in range(1, run.n_cables + 1):
            ax[1].plot(c["t"], c[f"Tt_{i}"], styles[k % 4], color=f"C{i - 1}",
                       label=f"cable {i}, {name}")
        for j in range(1, run.n_joints + 1):
            ax[2].plot(c["t"], np.degrees(c[f"theta{j}"] - c[f"theta{j}_d"]), styles[k % 4],
                       color=f"C{j + 2}", label=f"theta{j}, {name}")
    ax[0].set_ylabel("N")
    ax[0].set_title("antagonistic force: tension in the null space of J^T at the true pose")
    ax[1].set_ylabel("T [N]")
    ax[1].set_title("true cable tensions")
    ax[2].set_ylabel("deg")
    ax[2].set_title("joint error, true against desired")
    ax[2].set_xlabel("t [s]")
    _finish_panels(fig, ax, title, path)
