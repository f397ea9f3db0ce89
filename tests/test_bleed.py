"""The lateral bleed: the exact sparse matrix, and the voxel grid tested against it."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

import vdinv.bleed as bleed
from vdinv.bleed import bleed_among, bleed_grid, bleed_matrix, bleed_operator
from vdinv.errors import InputError


def _corrugated(n: int = 20000, seed: int = 1):
    """Centres (n, 3) mm on 1 mm tall ridges 0.5 mm wide every 1 mm over 6 x 6 mm, their areas
    (n,) mm^2, and colours (n, 3) in [0, 1] whose red is 1 on the ridges and 0 between them."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, 6.0, (n, 2))
    ridge = (xy[:, 0] % 1.0) < 0.5
    centres = np.c_[xy, np.where(ridge, 1.0, 0.0) + rng.uniform(0.0, 0.2, n)]
    colours = rng.uniform(0.0, 1.0, (n, 3))
    colours[:, 0] = ridge
    return centres, rng.uniform(0.5, 1.5, n), colours


def test_bleed_matrix_is_a_local_average():
    rng = np.random.default_rng(0)
    centroids = rng.uniform(0, 5, (300, 3))
    areas = rng.uniform(0.1, 1, 300)
    b = bleed_matrix(centroids, areas, 0.4)
    np.testing.assert_allclose(np.asarray(b.sum(axis=1)).ravel(), 1.0)
    rows, cols = b.nonzero()
    assert np.linalg.norm(centroids[rows] - centroids[cols], axis=1).max() <= 1.2 + 1e-9
    colours = rng.uniform(0, 1, (300, 3))
    assert (b @ colours).std() < colours.std()
    np.testing.assert_array_equal((bleed_matrix(centroids, areas, 0.0) @ colours), colours)


def test_the_bleeds_pair_estimate_is_close_and_an_exact_bleed_too_large_is_refused(monkeypatch):
    """The estimate from 2000 triangles' neighbours is within 5% of the pairs' count, and an exact
    matrix that would hold more than MAX_BLEED_PAIRS pairs stops with a message naming the key."""
    rng = np.random.default_rng(1)
    centroids, areas = rng.uniform(0, 5, (20000, 3)), rng.uniform(0.1, 1, 20000)
    tree = cKDTree(centroids)
    exact = len(tree.query_pairs(0.6, output_type="ndarray"))
    assert abs(bleed.bleed_pairs(tree, centroids, 0.6, np.random.default_rng(0)) / exact - 1.0) < 0.05
    monkeypatch.setattr(bleed, "MAX_BLEED_PAIRS", 0.5 * exact)
    with pytest.raises(InputError, match=r"lateral_bleed_mm: a bleed of 0.2 mm \(cut at 0.6 mm\) couples about "
                                         r"\S+ pairs of the print's triangles \(20000\), over the \S+ its matrix "
                                         r"may hold .*: use a profile"):
        bleed_matrix(centroids, areas, 0.2)
    monkeypatch.setattr(bleed, "MAX_BLEED_PAIRS", 2.0 * exact)
    assert bleed_matrix(centroids, areas, 0.2).nnz == 20000 + 2 * exact


def test_the_grid_bleed_is_within_its_stated_error_of_the_exact_one():
    """On 20,000 centres of a corrugated surface (ridges 0.5 mm wide, so the 0.3 mm bleed mixes
    ridge and floor), the grid is within 0.02 of the exact blur everywhere and 0.003 on average
    (measured 0.012 and 0.0013), where the blur itself moves the colours by far more."""
    centres, areas, colours = _corrugated()
    exact = bleed_matrix(centres, areas, 0.3) @ colours
    grid = bleed_grid(centres, areas, 0.3) @ colours
    error = np.abs(grid - exact)
    assert error.max() < 0.02 and error.mean() < 0.003
    assert np.abs(exact - colours).mean() > 10 * error.mean()
    single = bleed_grid(centres, areas, 0.3) @ colours[:, 0]  # one channel, as a vector
    np.testing.assert_allclose(single, grid[:, 0], rtol=0, atol=1e-12)


def test_the_grid_bleed_keeps_a_uniform_colour_and_its_transpose_is_its_adjoint():
    centres, areas, _ = _corrugated(5000, seed=2)
    op = bleed_grid(centres, areas, 0.3)
    np.testing.assert_allclose(op @ np.full((5000, 3), 0.4), 0.4, rtol=0, atol=1e-12)
    rng = np.random.default_rng(3)
    u, v = rng.normal(size=(5000, 3)), rng.normal(size=(5000, 3))
    assert np.sum(u * (op @ v)) == pytest.approx(np.sum((op.T @ u) * v), rel=1e-10)
    # its transpose is the exact matrix's up to the grid's error, 2% of a gradient through it (measured 0.9%)
    exact = bleed_matrix(centres, areas, 0.3)
    g = rng.uniform(0.0, 1.0, (5000, 3))
    scale = np.abs(exact.T @ g).mean()
    assert np.abs(op.T @ g - exact.T @ g).mean() < 0.02 * scale


def test_the_operator_takes_the_exact_matrix_where_it_fits_and_the_grid_beyond(monkeypatch):
    """Up to MAX_BLEED_PAIRS the operator is the exact sparse matrix; beyond it the grid, which
    refuses a print whose grid would exceed MAX_BLEED_VOXELS, naming the key and the voxels."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import LinearOperator

    centres, areas, colours = _corrugated(3000, seed=4)
    exact = bleed_operator(centres, areas, 0.3)
    assert sp.issparse(exact)
    assert sp.issparse(bleed_operator(centres, areas, 0.0))
    monkeypatch.setattr(bleed, "MAX_BLEED_PAIRS", 10)
    grid = bleed_operator(centres, areas, 0.3)
    assert isinstance(grid, LinearOperator)
    assert np.abs(grid @ colours - exact @ colours).max() < 0.02
    monkeypatch.setattr(bleed, "MAX_BLEED_VOXELS", 1000)
    with pytest.raises(InputError, match=r"lateral_bleed_mm: a bleed of 0.3 mm over the print's triangles \(3000\) "
                                         r"needs a grid of \S+ voxels of 0.15 mm, over the \S+ it may hold: use a"):
        bleed_operator(centres, areas, 0.3)


def test_a_print_too_dense_for_the_exact_matrix_bleeds_on_the_grid(monkeypatch):
    """The check's printed object: with the exact matrix refused (MAX_BLEED_PAIRS = 0), its
    triangles' colours come from the grid, within its error of the exact ones (measured 0.016 at most,
    0.0022 on average), and bled as far (0.17 on average from the unbled colours)."""
    from mitsuba_cases import random_design
    from vdinv.mitsuba_scene import printed_object
    from vdinv.printers import load_printer

    design, polyjet = random_design(12, 12, seed=3), load_printer("polyjet-j850")
    exact = printed_object(design, polyjet, "surface").colors
    monkeypatch.setattr(bleed, "MAX_BLEED_PAIRS", 0)
    grid = printed_object(design, polyjet, "surface").colors
    flat = printed_object(design, polyjet, "albedo").colors
    assert np.abs(grid - exact).max() < 0.03
    assert np.abs(grid - flat).mean() > 10 * np.abs(grid - exact).mean()


@pytest.mark.parametrize("pairs", [2e7, 0])  # the exact matrix, and the grid
def test_a_bleed_among_some_points_keeps_the_others_colours(monkeypatch, pairs):
    """Points outside ``among`` keep their colour and lend none; those inside bleed among
    themselves alone, as the bleed of them by themselves does, through ``@`` and ``.T``."""
    monkeypatch.setattr(bleed, "MAX_BLEED_PAIRS", pairs)
    centres, areas, colours = _corrugated(4000, seed=5)
    among = np.random.default_rng(6).uniform(size=4000) < 0.7
    op = bleed_among(centres, areas, 0.3, among)
    alone = bleed_operator(centres[among], areas[among], 0.3)
    out = op @ colours
    np.testing.assert_array_equal(out[~among], colours[~among])
    np.testing.assert_allclose(out[among], alone @ colours[among], rtol=0, atol=1e-12)
    back = op.T @ colours
    np.testing.assert_array_equal(back[~among], colours[~among])
    np.testing.assert_allclose(back[among], alone.T @ colours[among], rtol=0, atol=1e-12)
