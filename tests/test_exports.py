"""Exports: round trips of geometry and colours, and refusals that write nothing."""

import numpy as np
import pytest
import trimesh

from vdinv.cli import main
from vdinv.designs import Design, save
from vdinv.exports import export, printable_mesh
from vdinv.imaging import to_srgb8
from vdinv.printers import load_printer


@pytest.fixture
def design():
    rng = np.random.default_rng(0)
    h = np.round(rng.uniform(0, 3, (5, 6)), 3)
    return Design(h, rng.uniform(0, 1, (5, 6, 3)), 0.5, rng.uniform(0, 1, (5, 6, 5, 3)))


def test_ply_round_trip(design, tmp_path):
    printer = load_printer("polyjet-j850")
    mesh = printable_mesh(design, printer)
    back = trimesh.load(export(design, printer, "ply", tmp_path), process=False)
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-5)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_array_equal(back.visual.face_colors[:, :3], to_srgb8(mesh.face_colors))
    assert back.is_watertight
    z = np.unique(np.round(back.vertices[:, 2], 6))
    np.testing.assert_allclose(z[z > 0] / printer.layer_height_mm, np.round(z[z > 0] / printer.layer_height_mm),
                               atol=1e-3)  # heights snapped to layers


def test_glb_round_trip_keeps_linear_face_colours(design, tmp_path):
    printer = load_printer("polyjet-j850")
    mesh = printable_mesh(design, printer)
    scene = trimesh.load(export(design, printer, "glb", tmp_path), process=False)
    (geom,) = scene.geometry.values()
    tri_colours = geom.visual.vertex_colors[geom.faces[:, 0], :3]
    np.testing.assert_array_equal(tri_colours, np.round(mesh.face_colors * 255).astype(np.uint8))
    np.testing.assert_allclose(geom.vertices[geom.faces].reshape(-1, 3), mesh.vertices[mesh.faces].reshape(-1, 3),
                               atol=1e-5)


@pytest.mark.parametrize("kwargs, message", [
    (dict(n=700), "build volume"), (dict(top=300.0), "build volume"), (dict(pitch=0.1), "feature size"),
])
def test_unprintable_designs_are_refused_and_nothing_is_written(tmp_path, capsys, kwargs, message):
    n, top, pitch = kwargs.get("n", 4), kwargs.get("top", 2.0), kwargs.get("pitch", 0.5)
    path = tmp_path / "d.npz"
    save(Design(np.full((1, n), top), np.full((1, n, 3), 0.5), pitch), path)
    out = tmp_path / "out"
    assert main(["export", str(path), "--printer", "fdm-4color", "--format", "ply", "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())
