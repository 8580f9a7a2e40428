"""render: PNG and GIF of a small trajectory (matplotlib Agg), the default frame,
progress on stderr."""

import sys

import numpy as np
import pytest
from PIL import Image

import fastparticles as fp
from fastparticles.render import default_frame, render

pytest.importorskip("matplotlib")

SCALE = [1.0, 2.0, 5.0, 3.0, 0.5]  # frame 2 spreads most


def trajectory():
    rng = np.random.default_rng(3)
    base = rng.random((60, 3)) - 0.5
    x = np.stack([base * s + [0.0, 0.0, 1.0] for s in SCALE])
    t = np.arange(len(SCALE)) * 0.125
    return fp.Trajectory(t=t, x=x, steps=40)


@pytest.fixture
def saved(tmp_path):
    p = tmp_path / "r.npz"
    trajectory().save(p, springs=[[0, 1], [1, 2]], meta={"scene": "small.toml"})
    return p


def pixels(path, frame=0):
    with Image.open(path) as im:
        im.seek(frame)
        return np.asarray(im.convert("RGB"), np.float64)


def test_default_frame_is_the_one_of_largest_spread():
    x = trajectory().x
    assert default_frame(x) == 2
    x[4, 0] = np.nan  # a non-finite particle is left out, not a NaN spread
    assert default_frame(x) == 2
    assert default_frame(np.zeros((3, 0, 3))) == 0


def test_png_shows_the_default_frame_unless_told(saved, tmp_path):
    render(saved, tmp_path / "d.png")
    render(saved, tmp_path / "f2.png", frame=2)
    render(saved, tmp_path / "last.png", frame=-1)
    with Image.open(tmp_path / "d.png") as im:
        assert im.format == "PNG" and im.size == (500, 500)
    d = pixels(tmp_path / "d.png")
    np.testing.assert_array_equal(d, pixels(tmp_path / "f2.png"))
    assert np.any(d != pixels(tmp_path / "last.png"))
    with pytest.raises(ValueError, match="has 5 frames"):
        render(saved, tmp_path / "x.png", frame=5)


def test_gif_has_every_frame_and_matches_the_pngs(saved, tmp_path):
    gif = render(saved, tmp_path / "r.gif", fps=5)
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == 5 and im.size == (500, 500)
        assert im.info["duration"] == 200  # 5 frames per second
    # each GIF frame is the picture of its frame (the blitted points and
    # title over the background), up to the GIF's 256 colours
    for j in range(5):
        render(saved, tmp_path / f"{j}.png", frame=j)
    for j, other in ((0, 2), (1, 3), (2, 4), (3, 0), (4, 0)):
        g = pixels(gif, j)
        same = np.mean(np.abs(g - pixels(tmp_path / f"{j}.png")))
        assert same < 0.2
        assert same < 0.5 * np.mean(np.abs(g - pixels(tmp_path / f"{other}.png")))
    render(saved, tmp_path / "three.gif", max_frames=3)
    with Image.open(tmp_path / "three.gif") as im:
        assert im.n_frames == 3


def test_render_reads_a_vtk_output(tmp_path):
    trajectory().save(tmp_path / "r.pvd", meta={"scene": "s.toml"})  # the same title
    render(tmp_path / "r.pvd", tmp_path / "v.png", frame=1)
    trajectory().save(tmp_path / "r.npz", meta={"scene": "s.toml"})
    render(tmp_path / "r.npz", tmp_path / "n.png", frame=1)
    np.testing.assert_array_equal(pixels(tmp_path / "v.png"), pixels(tmp_path / "n.png"))


def test_progress_shows_when_asked(saved, tmp_path, capsys, monkeypatch):
    render(saved, tmp_path / "a.gif")
    assert capsys.readouterr().err == ""
    render(saved, tmp_path / "b.gif", progress=True)
    err = capsys.readouterr().err
    assert "render" in err and "5/5" in err
    monkeypatch.setitem(sys.modules, "tqdm", None)  # tqdm not installed: a plain counter
    render(saved, tmp_path / "c.gif", progress=True)
    assert capsys.readouterr().err.endswith("render: frame 5/5\n")
    render(saved, tmp_path / "d.gif", progress="auto")  # stderr is not a terminal here
    assert capsys.readouterr().err == ""
