"""The paths of a swarm in the plane (``<label>_swarm.png``): every agent's path from its start (o) to its end (s),
the arena, and the closest approach of the run marked (the two agents, their discs of diameter r0 and the line
between them); beside it, the smallest pairwise distance against time with r0."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rise_cbf.harness.runs.plot_style import MAX_POINTS, peak_decimate, pyplot, save, stride_of
from rise_cbf.harness.runs.swarm_verdicts import pairwise_distances


def plot_swarm(t, x, summary: dict, path: Path, arena: float, r0: float, max_points: int = MAX_POINTS) -> Path:
    """x-y paths of the N agents of x (samples, 2N) and min_ij |p_i - p_j| (t), the closest approach marked."""
    plt = pyplot()
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    agents = x.shape[1] // 2
    pos = x.reshape(len(t), agents, 2)
    d, i, j = pairwise_distances(x, agents)
    k = int(np.nanargmin(d))
    fig, (ax, ad) = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.15, 1]})
    stride = stride_of(len(t), max_points)
    rows = np.union1d(np.arange(0, len(t), stride), [k, len(t) - 1])
    colors = plt.get_cmap("hsv")(np.linspace(0.0, 1.0, agents, endpoint=False))
    for a in range(agents):
        ax.plot(pos[rows, a, 0], pos[rows, a, 1], color=colors[a], lw=0.9, alpha=0.8)
        ax.plot(pos[0, a, 0], pos[0, a, 1], "o", color=colors[a], ms=4)
        ax.plot(pos[-1, a, 0], pos[-1, a, 1], "s", color=colors[a], ms=4)
    ax.add_patch(plt.Rectangle((-arena, -arena), 2 * arena, 2 * arena, fill=False, ec="k", lw=1.2, ls="--"))
    closest = d[k] < r0
    mark = "#d62728" if closest else "k"
    for a in (i[k], j[k]):
        ax.add_patch(plt.Circle(tuple(pos[k, a]), r0 / 2.0, fill=False, ec=mark, lw=1.6, zorder=6))
    ax.plot(pos[k, [i[k], j[k]], 0], pos[k, [i[k], j[k]], 1], "-", color=mark, lw=1.6, zorder=6,
            label=f"closest: agents {i[k] + 1}, {j[k] + 1}, {d[k]:.4g} m at t = {t[k]:.4g} s (discs of diameter r0)")
    ax.plot([], [], "ko", ms=4, label="start")
    ax.plot([], [], "ks", ms=4, label=f"t = {t[-1]:.4g} s")
    ax.plot([], [], "k--", lw=1.2, label=f"arena |x|, |y| <= {arena:g} m")
    ax.set_aspect("equal", adjustable="box")
    pad = 0.05 * arena
    ax.set_xlim(-arena - pad, arena + pad)
    ax.set_ylim(-arena - pad, arena + pad)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", framealpha=0.9)
    td, dd = peak_decimate(t, -d, max_points)
    ad.plot(td, -dd, color="C0", lw=1.2, label="min_ij |p_i - p_j|")
    ad.axhline(r0, color="#d62728", ls="--", lw=1.2, label=f"r0 = {r0:g} m (collision below)")
    ad.plot(t[k], d[k], "X" if closest else "o", color=mark, ms=9, mfc="none" if not closest else mark,
            label=f"min {d[k]:.4g} m at t = {t[k]:.4g} s")
    ad.set_xlabel("t [s]")
    ad.set_ylabel("smallest pairwise distance [m]")
    ad.set_ylim(0.0, max(2.5 * r0, float(np.nanmax(d[: max(1, len(d) // 4)])) * 1.05))
    ad.grid(alpha=0.3)
    ad.legend(fontsize=8, loc="upper right")
    word = "no collision" if not closest else "COLLISION"
    fig.suptitle(f"{summary.get('scenario', summary.get('case', ''))} ({summary.get('mode')}): {agents} agents, "
                 f"min distance {d[k]:.4g} m vs r0 = {r0:g} m ({word})", fontsize=11)
    fig.tight_layout()
    save(fig, path)
    return Path(path)
