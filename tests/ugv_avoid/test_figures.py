"""A figure's PNG: cropped to what it draws plus the margin, and whole where it reaches past its canvas."""

import io

import numpy as np
from PIL import Image

from ugv_avoid import figures


def pixels(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)))


def test_a_figure_is_cropped_to_what_it_draws_with_the_margin():
    figure = figures._new_figure(6.0, 4.0)
    axes = figure.subplots()
    axes.set_visible(False)
    figure.text(0.5, 0.5, "x" * 10, ha="center", va="center")
    image = pixels(figures._png(figure))
    pad = round(figures._PAD_IN * figure.dpi)
    drawn = np.any(image != image[0, 0], axis=2)
    rows, cols = np.flatnonzero(drawn.any(axis=1)), np.flatnonzero(drawn.any(axis=0))
    assert image.shape[0] < 4.0 * figure.dpi / 4 and image.shape[1] < 6.0 * figure.dpi / 2  # the text, not the canvas
    assert (rows[0], cols[0]) == (pad, pad) and (rows[-1], cols[-1]) == (image.shape[0] - 1 - pad, image.shape[1] - 1 - pad)


def test_a_legend_wider_than_the_canvas_is_kept_whole():
    figure = figures._new_figure(3.0, 3.0)
    axes = figure.subplots()
    for k in range(8):
        axes.plot([0, 1], [k, k], label=f"a long controller name {k}")
    figure.legend(loc="outside lower center", ncols=8)
    image = pixels(figures._png(figure))
    assert image.shape[1] > 3.0 * figure.dpi * 2  # the tight box takes in the legend past the canvas
    drawn = np.any(image != image[0, 0], axis=2)
    assert not (drawn[[0, -1]].any() or drawn[:, [0, -1]].any())  # with a margin all round


def test_one_panel_of_trajectories_keeps_its_legend_on_the_canvas(monkeypatch):
    """The paper field's panel: its legend of every controller beside it, on the canvas, so the PNG is one draw
    cropped (savefig's tight box, the fallback for a drawing past the canvas, is never called)."""
    from matplotlib.figure import Figure

    from ugv_gym.scenarios import paper_layout

    def no_tight_box(*args, **kwargs):
        raise AssertionError("the figure reached past its canvas: savefig's tight box was taken")

    monkeypatch.setattr(Figure, "savefig", no_tight_box)
    controllers = ["fuzzy", "fnn-table2", "fnn-table3", "fnn-paper", "fnn", "fnn-memory", "fnn-design", "ppo", "expert",
                   "expert-sensed"]
    layout = paper_layout()
    path = np.array([[layout.start.x, layout.start.y, 0.0], [2.0, 2.0, 45.0], [3.0, 2.5, 30.0]])
    runs = {name: figures.Run({"pose": path + [0.02 * k, 0.0, 0.0]}, "collision" if k == 0 else "success")
            for k, name in enumerate(controllers)}
    image = pixels(figures.trajectory_figure([("paper", layout, runs)], controllers))
    assert image.shape[1] > image.shape[0]  # the legend beside the square field, not under it
