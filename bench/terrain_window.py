"""Benchmark: the Twin on the ISO F 2-D field (a height-field window that follows the robot, polibot_sim.terrain.window)
beside the paper's 10 m 1-D ISO profile: real-time factor, and what the re-centrings cost.

    python bench/terrain_window.py                 # RTF side by side, best of 3, alternating; re-centring cost
    python bench/terrain_window.py --plot docs/terrain_recentre_force.png   # the belt loads around one re-centring

The RTF is the physics loop only (Twin.step), after the model is built, straight ahead; the 1-D profile is driven
at 0.5 m/s for 10 s (it is 10 m long), the 2-D field at 0.5 and at 1 m/s (a re-centring every 1.5 m).  The
re-centring cost is the window's own clock (tiles computed, the block copied into hfield_data, the geom moved, the
world's bounding-volume tree refitted), per re-centring and as a share of the run's wall time.
"""
from __future__ import annotations

import sys
import time

import mujoco
import numpy as np

from polibot_sim.physics.core import Twin
from polibot_sim.terrain.window import WindowSpec, world_terrain
from polibot_sim.terrain.world import make_world


def run(ground, speed: float, seconds: float) -> dict:
    tw = Twin(terrain=ground)
    tw.set_sprocket_speed(speed / tw.r_s, speed / tw.r_s)
    tw.advance(0.5)
    w = tw.window
    r0, s0 = (w.recentres, w.seconds) if w is not None else (0, 0.0)
    t0 = time.perf_counter()
    for _ in range(int(round(seconds / tw.control_period))):
        tw.step()
    wall = time.perf_counter() - t0
    out = {"rtf": seconds / wall, "wall": wall}
    if w is not None:
        out.update(recentres=w.recentres - r0, recentre_s=w.seconds - s0, tiles=tw.terrain.lattice.computed,
                   tile_s=tw.terrain.lattice.seconds)
    return out


def main_rtf() -> None:
    cases = {"1-D ISO F 10 m, 0.5 m/s": ("iso_1d", 0.5), "2-D ISO F, 0.5 m/s": ("iso_f", 0.5),
             "2-D ISO F, 1.0 m/s": ("iso_f", 1.0)}
    best: dict[str, dict] = {}
    for _ in range(3):
        for label, (kind, v) in cases.items():
            r = run("iso" if kind == "iso_1d" else make_world(kind), v, 10.0)
            if label not in best or r["rtf"] > best[label]["rtf"]:
                best[label] = r
    print(f"mujoco {mujoco.__version__}; 10 s simulated straight ahead, best of 3, alternating")
    print(f"{'terrain':<26} {'RTF':>7} {'re-centrings':>13} {'ms each':>8} {'share':>6}")
    for label, r in best.items():
        if "recentres" in r and r["recentres"]:
            each = r["recentre_s"] / r["recentres"] * 1e3
            print(f"{label:<26} {r['rtf']:6.1f}x {r['recentres']:13d} {each:8.1f} {r['recentre_s'] / r['wall']:5.1%}")
        else:
            print(f"{label:<26} {r['rtf']:6.1f}x {'-':>13} {'-':>8} {'-':>6}")
    r = best["2-D ISO F, 1.0 m/s"]
    print(f"2-D tiles (32 x 32 samples, 3072 waves): {r['tiles']} computed in {r['tile_s']:.2f} s, "
          f"{r['tile_s'] / r['tiles'] * 1e3:.2f} ms each")


def _loads(tw, side, d) -> np.ndarray:
    nc = d.ncon
    g = d.contact.geom[:nc]
    f = d.efc_force[d.contact.efc_address[:nc]]
    s = np.maximum(side[g[:, 0]], side[g[:, 1]])
    return np.bincount(s[s >= 0], f[s >= 0], 2)


def trace(ground, periods: int) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float]]]:
    """Per physics step: time and each side's belt load; and the (time, x) of the window's re-centrings."""
    tw = Twin(terrain=ground)
    side = np.full(tw.model.ngeom, -1)
    for k, s in enumerate(("left", "right")):
        side[tw.info.belt_geoms[s]] = k
    tw.set_sprocket_speed(1.0 / tw.r_s, 1.0 / tw.r_s)
    t, f, at = [], [], []
    for _ in range(periods):
        n0 = tw.window.recentres
        t_start = tw.time
        tw.step(record=lambda d: (t.append(d.time), f.append(_loads(tw, side, d))))
        if tw.window.recentres > n0:
            at.append((t_start, float(tw.data.qpos[0])))
    return np.array(t), np.array(f), at


def main_plot(path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    world = make_world("iso_f")
    t, f, at = trace(world, 500)
    tb, fb, atb = trace(world_terrain(world, WindowSpec(half=10.0, recentre=8.0)), 500)
    assert not atb and len(at) >= 2
    tc, xc = at[1]  # the second re-centring (the first is near the start's settling)
    k = (t > tc - 0.25) & (t < tc + 0.25)
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j, (name, col) in enumerate((("left", "tab:blue"), ("right", "tab:orange"))):
        ax.plot(t[k] - tc, f[k, j], color=col, lw=1.2, label=f"{name} belt, window re-centred at t = 0")
        ax.plot(tb[k] - tc, fb[k, j], color="k", lw=0.6, ls="--")
        bx.plot(t[k] - tc, f[k, j] - fb[k, j], color=col, lw=1.0, label=f"{name}: difference")
    for a in (ax, bx):
        a.axvline(0.0, color="r", lw=0.8)
    ax.set_ylabel("ground's normal force on the belt, N")
    ax.set_title(f"ISO F 2-D field at 1 m/s: belt loads per 2.5 ms physics step around a re-centring\n"
                 f"of the 8 m height-field window (t = {tc:.2f} s, x = {xc:.2f} m; dashed: a window that never "
                 f"re-centres)", fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    bx.set_ylabel("re-centred - never re-centred, N")
    bx.set_xlabel("time from the re-centring, s")
    bx.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    step = np.abs(np.diff(f[k], axis=0)).max(axis=1)
    i = int(np.searchsorted(t[k], tc))
    print(f"wrote {path}: re-centring at t {tc:.3f} s; load step across it {step[i - 1]:.2f} N, steps within "
          f"0.25 s median {np.median(step):.2f} N, max {step.max():.2f} N; |difference| <= "
          f"{np.abs(f[k] - fb[k]).max():.4f} N")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--plot"]:
        main_plot(sys.argv[2] if len(sys.argv) > 2 else "docs/terrain_recentre_force.png")
    else:
        main_rtf()
