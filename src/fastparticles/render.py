"""``fastparticles render``: a run output to a PNG (one frame) or a GIF (all frames).

Drawn with matplotlib's Agg backend as a 3D scatter, springs as lines; the
axes are fixed over the whole run so a GIF does not jump.

A GIF draws the axes once: the view never changes, so the panes, grid and
ticks are kept as a background image and each frame only redraws the points,
the springs and the title on a copy of it (blitting), then goes to PIL.
"""

import os
import sys

import numpy as np

from .outputs import load, need

__all__ = ["render", "default_frame"]


def _axes_limits(x):
    lo, hi = np.nanmin(x, axis=(0, 1)), np.nanmax(x, axis=(0, 1))
    mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-9) * 1.05
    return [(m - half, m + half) for m in mid]


def default_frame(x):
    """The frame a PNG shows by default: the one whose particles spread most.

    The spread is the mean squared distance from the frame's centroid [m^2]
    (finite positions only), so a burst, a plume or rain in the air is shown
    rather than drops lying on the floor at the end.  The first such frame
    wins a tie.

    Parameters
    ----------
    x : ndarray, shape (K, N, 3)
        Positions [m].

    Returns
    -------
    int
        The frame's index, in ``0..K-1``.
    """
    x = np.asarray(x, np.float64)
    if x.shape[0] == 0 or x.shape[1] == 0:
        return 0
    spread = np.empty(x.shape[0])
    for j in range(x.shape[0]):  # one frame at a time: no K x N x 3 temporary
        f = x[j][np.all(np.isfinite(x[j]), axis=1)]
        spread[j] = np.mean(np.sum((f - f.mean(axis=0)) ** 2, axis=1)) if len(f) else -1.0
    return int(np.argmax(spread))


class _Counter:
    """Progress without tqdm: ``render: frame j/k`` rewritten on stderr."""

    def __init__(self, total):
        self.total, self.done = total, 0

    def update(self, n=1):
        self.done += n
        sys.stderr.write(f"\rrender: frame {self.done}/{self.total}")
        sys.stderr.flush()

    def close(self):
        sys.stderr.write("\n")
        sys.stderr.flush()


class _Silent:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _progress(total, show):
    """tqdm on stderr when installed, else a plain counter; nothing unless ``show``
    (True, or "auto": when stderr is a terminal)."""
    if show == "auto":
        show = sys.stderr.isatty()
    if not show:
        return _Silent()
    try:
        import tqdm
    except ImportError:
        return _Counter(total)
    return tqdm.tqdm(total=total, desc="render", unit="frame", file=sys.stderr,
                     dynamic_ncols=True)


def _marker_sizes(radius, limits, size):
    """Scatter sizes [points^2] that draw spheres of ``radius`` [m] about to
    scale: the axes' box spans about 0.55 of the figure's ``size`` inches (72
    points each) for the widest axis range (the 3D projection shrinks it by a
    varying amount, so this is approximate)."""
    span = max(hi - lo for lo, hi in limits) or 1.0
    per_metre = 0.55 * size * 72.0 / span
    return np.maximum((2.0 * radius * per_metre) ** 2, 0.5)


def _figure(xs, keep, springs, frame, limits, size, elev, azim, radius=None):
    """The 3D figure of frame ``frame`` of ``xs`` (K, N, 3): particles ``keep``
    coloured by height, springs as lines; returns (fig, ax, points, lines or
    None, the label text), which ``render`` updates per frame."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    fig = plt.figure(figsize=(size, size), dpi=100)
    ax = fig.add_subplot(projection="3d")
    ax.view_init(elev=elev, azim=azim)
    ax.set(xlim=limits[0], ylim=limits[1], zlim=limits[2], xlabel="x [m]", ylabel="y [m]",
           zlabel="z [m]")
    # At most 4-5 ticks per axis: matplotlib's default puts 7-9 on a 5-inch 3D
    # plot, and the x and y labels run into each other.
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(nbins=4))
    ax.tick_params(labelsize=8)
    ax.set_box_aspect((1, 1, 1))
    dot = (max(0.5, min(12.0, 3000.0 / max(len(keep), 1))) if radius is None
           else _marker_sizes(radius[keep], limits, size))
    x0 = xs[frame][keep]
    pts = ax.scatter(x0[:, 0], x0[:, 1], x0[:, 2], s=dot, c=x0[:, 2], cmap="viridis",
                     vmin=limits[2][0], vmax=limits[2][1], depthshade=True, linewidths=0)
    lines = None
    if len(springs):
        x0 = xs[frame]
        lines = Line3DCollection(np.stack([x0[springs[:, 0]], x0[springs[:, 1]]], axis=1),
                                 colors="0.35", linewidths=0.4, alpha=0.6)
        ax.add_collection3d(lines, autolim=False)
    # A figure text, not the axes' title: its place is fixed, so the blitted
    # GIF frames and a PNG put it at the same pixels.
    label = fig.text(0.5, 0.9, "", ha="center", va="center", fontsize=12)
    return fig, ax, pts, lines, label


def render(result, out, frame=None, max_points=20_000, max_frames=120, fps=20, size=5.0,
           elev=20.0, azim=-60.0, progress=False):
    """Draw the output file ``result`` into ``out`` (``.png`` or ``.gif``).

    Parameters
    ----------
    result : str or os.PathLike
        An output of ``fastparticles run`` or :meth:`Trajectory.save` (any format).
    out : str or os.PathLike
        The picture to write: ``.png`` (one frame) or ``.gif`` (the run).
    frame : int, optional
        Frame of a PNG (negative counts from the end); default
        :func:`default_frame`, the frame of largest spread.
    max_points : int
        At most this many particles are drawn (an even subsample, same every frame).
    max_frames : int
        A GIF shows at most this many frames, evenly spaced.
    fps : int
        GIF frames per second.
    size : float
        Picture width and height [inches, at 100 dpi].
    elev, azim : float
        View elevation and azimuth [degrees].
    progress : bool or "auto"
        Show the frames drawn on stderr (tqdm when installed, else a counter);
        "auto": when stderr is a terminal.

    Returns
    -------
    str or os.PathLike
        ``out``.
    """
    kind = os.path.splitext(str(out))[1].lower()
    if kind not in (".png", ".gif"):
        raise ValueError(f"--out {out}: must end in .png or .gif")
    need("matplotlib", "plot", "render")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = load(result)
    k, n = res.x.shape[0], res.x.shape[1]
    if k == 0:
        raise ValueError(f"{result}: the output has no frames")
    if frame is not None and not -k <= frame < k:
        raise ValueError(f"--frame {frame}: the output has {k} frames (valid: {-k}..{k - 1})")
    keep = np.arange(n) if n <= max_points else np.linspace(0, n - 1, max_points).astype(int)
    springs = res.springs if n <= max_points else np.zeros((0, 2), np.int64)
    if frame is None:
        frame = default_frame(res.x[:, keep])
    limits = _axes_limits(res.x[:, keep]) if n else [(-1, 1)] * 3
    title = os.path.basename(str(res.meta.get("scene", result)))

    radius = res.radius if res.radius is not None and np.any(res.radius > 0) else None
    fig, ax, pts, lines, label = _figure(res.x, keep, springs, frame, limits, size, elev, azim,
                                         radius)
    moving = [a for a in (lines, pts) if a is not None]

    def update(j):
        x = res.x[j]
        pts._offsets3d = (x[keep, 0], x[keep, 1], x[keep, 2])  # no public setter in 3D
        pts.set_array(x[keep, 2])  # colour by height
        if lines is not None:
            lines.set_segments(np.stack([x[springs[:, 0]], x[springs[:, 1]]], axis=1))
        label.set_text(f"{title}   t = {res.t[j]:.3f} s")

    try:
        if kind == ".png":
            update(frame)
            fig.savefig(out, dpi=100)
        else:
            frames = np.unique(np.linspace(0, k - 1, min(k, max_frames)).astype(int))
            _gif(fig, ax, moving, label, update, frames, out, fps, progress)
    finally:
        plt.close(fig)
    return out


def _gif(fig, ax, moving, label, update, frames, out, fps, progress):
    """Write the GIF: the axes drawn once as a background, then per frame only
    the ``moving`` artists and the ``label`` on a copy of it."""
    from PIL import Image

    canvas = fig.canvas
    for a in moving + [label]:
        a.set_visible(False)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    for a in moving + [label]:
        a.set_visible(True)

    def draw(j):
        update(j)
        canvas.restore_region(background)
        for a in moving:
            a.do_3d_projection()  # Axes3D.draw would: project to the view
            ax.draw_artist(a)
        fig.draw_artist(label)
        return Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3])

    # Each frame gets its own 256 colours (PIL's median cut, as the GIF writer
    # would do): a palette shared by all frames, taken from a few of them,
    # misses the colours of the frames between (a fountain's drops turn grey).
    images = []
    bar = _progress(len(frames), progress)
    try:
        for j in frames:
            images.append(draw(j).quantize(256))
            bar.update(1)
    finally:
        bar.close()
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(round(1000 / fps)), loop=0)

