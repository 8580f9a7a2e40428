"""``fastparticles render``: a run output to a PNG (one frame) or a GIF (all frames).

Drawn with matplotlib's Agg backend as a 3D scatter, springs as lines; the
axes are fixed over the whole run so a GIF does not jump.
"""

import os

import numpy as np

from .outputs import load, need

__all__ = ["render"]


def _axes_limits(x):
    lo, hi = np.nanmin(x, axis=(0, 1)), np.nanmax(x, axis=(0, 1))
    mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-9) * 1.05
    return [(m - half, m + half) for m in mid]


def render(result, out, frame=-1, max_points=20_000, max_frames=120, fps=20, size=5.0,
           elev=20.0, azim=-60.0):
    """Draw the output file ``result`` into ``out`` (``.png`` or ``.gif``).

    Parameters
    ----------
    frame : int
        Frame of a PNG (default the last).
    max_points : int
        At most this many particles are drawn (an even subsample, same every frame).
    max_frames : int
        A GIF shows at most this many frames, evenly spaced.
    """
    kind = os.path.splitext(str(out))[1].lower()
    if kind not in (".png", ".gif"):
        raise ValueError(f"--out {out}: must end in .png or .gif")
    need("matplotlib", "plot", "render")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    res = load(result)
    k, n = res.x.shape[0], res.x.shape[1]
    if k == 0:
        raise ValueError(f"{result}: the output has no frames")
    if not -k <= frame < k:
        raise ValueError(f"--frame {frame}: the output has {k} frames (valid: {-k}..{k - 1})")
    keep = np.arange(n) if n <= max_points else np.linspace(0, n - 1, max_points).astype(int)
    springs = res.springs if n <= max_points else np.zeros((0, 2), np.int64)
    limits = _axes_limits(res.x[:, keep]) if n else [(-1, 1)] * 3
    title = os.path.basename(str(res.meta.get("scene", result)))

    fig = plt.figure(figsize=(size, size), dpi=100)
    ax = fig.add_subplot(projection="3d")
    ax.view_init(elev=elev, azim=azim)
    ax.set(xlim=limits[0], ylim=limits[1], zlim=limits[2], xlabel="x [m]", ylabel="y [m]",
           zlabel="z [m]")
    ax.set_box_aspect((1, 1, 1))
    dot = max(0.5, min(12.0, 3000.0 / max(len(keep), 1)))
    x0 = res.x[frame][keep]
    pts = ax.scatter(x0[:, 0], x0[:, 1], x0[:, 2], s=dot, c=x0[:, 2], cmap="viridis",
                     vmin=limits[2][0], vmax=limits[2][1], depthshade=True, linewidths=0)
    lines = None
    if len(springs):
        x0 = res.x[frame]
        lines = Line3DCollection(np.stack([x0[springs[:, 0]], x0[springs[:, 1]]], axis=1),
                                 colors="0.35", linewidths=0.4, alpha=0.6)
        ax.add_collection3d(lines, autolim=False)
    label = ax.set_title("")

    def draw(j):
        x = res.x[j]
        pts._offsets3d = (x[keep, 0], x[keep, 1], x[keep, 2])  # no public setter in 3D
        pts.set_array(x[keep, 2])  # colour by height
        if lines is not None:
            lines.set_segments(np.stack([x[springs[:, 0]], x[springs[:, 1]]], axis=1))
        label.set_text(f"{title}   t = {res.t[j]:.3f} s")

    try:
        if kind == ".png":
            draw(frame)
            fig.savefig(out, dpi=100)
        else:
            frames = np.unique(np.linspace(0, k - 1, min(k, max_frames)).astype(int))
            anim = animation.FuncAnimation(fig, draw, frames=frames, blit=False)
            anim.save(out, writer=animation.PillowWriter(fps=fps))
    finally:
        plt.close(fig)
    return out
