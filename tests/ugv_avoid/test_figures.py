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
