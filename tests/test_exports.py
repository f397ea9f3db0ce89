"""Exports: round trips of geometry and colours in every format, and refusals that write nothing."""

import dataclasses
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from vdinv.cli import main
from vdinv.colorimetry import delta_e_2000
from vdinv.designs import Design, save
from vdinv.errors import InputError
from vdinv.exports import FORMATS, export, palette_indices, printable_mesh
from vdinv.imaging import to_srgb8
from vdinv.mesh import check_closed
from vdinv.printers import load_printer

PRINTERS = Path(__file__).parent.parent / "vdinv" / "printers"


@pytest.fixture
def design():
    rng = np.random.default_rng(0)
    h = np.round(rng.uniform(0, 3, (5, 6)), 3)
    return Design(h, rng.uniform(0, 1, (5, 6, 3)), 0.5, rng.uniform(0, 1, (5, 6, 5, 3)))


@pytest.fixture
def printer():
    return load_printer("polyjet-j850")


@pytest.fixture
def mesh(design, printer):
    return printable_mesh(design, printer)


def written(design, printer, fmt, out):
    """Export and check that exactly the returned files, and no temporary ones, are in ``out``."""
    paths = export(design, printer, fmt, out)
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in paths)
    return {p.name: p for p in paths}


def sample(image, uv):
    """The texels (n, 3) of ``image`` (h, w, 3), row 0 at the top, at texture coordinates ``uv``
    (n, 2) with the origin at the lower left."""
    h, w = image.shape[:2]
    return image[np.floor((1 - uv[:, 1]) * h).astype(int), np.floor(uv[:, 0] * w).astype(int)]


def nearest_palette_names(colours, printer):
    """The name of the palette colour nearest (CIEDE2000) to each linear colour, by brute force."""
    names = list(printer.palette)
    de = np.stack([delta_e_2000(colours, np.broadcast_to(p, colours.shape)) for p in printer.primaries], axis=1)
    return [names[i] for i in np.argmin(de, axis=1)]


def test_ply_round_trip(design, printer, mesh, tmp_path):
    back = trimesh.load(written(design, printer, "ply", tmp_path)["design.ply"], process=False)
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-5)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_array_equal(back.visual.face_colors[:, :3], to_srgb8(mesh.face_colors))
    assert back.is_watertight
    z = np.unique(np.round(back.vertices[:, 2], 6))
    np.testing.assert_allclose(z[z > 0] / printer.layer_height_mm, np.round(z[z > 0] / printer.layer_height_mm),
                               atol=1e-3)  # heights snapped to layers


def test_glb_round_trip_keeps_srgb8_face_colours(design, printer, mesh, tmp_path):
    path = written(design, printer, "glb", tmp_path)["design.glb"]
    data = path.read_bytes()  # the GLB's JSON chunk: after the 12-byte header, its length, type and text
    length = int.from_bytes(data[12:16], "little")
    assert data[16:20] == b"JSON"
    tree = json.loads(data[20:20 + length])
    assert tree["samplers"] == [{"magFilter": 9728, "minFilter": 9728, "wrapS": 33071, "wrapT": 33071}]
    assert tree["textures"] and all(t["sampler"] == 0 for t in tree["textures"])  # nearest texels, no mipmaps
    scene = trimesh.load(path, process=False)
    (geom,) = scene.geometry.values()
    image = np.asarray(geom.visual.material.baseColorTexture.convert("RGB"))
    for corner in range(3):  # every corner of a triangle reads its face's colour
        np.testing.assert_array_equal(sample(image, geom.visual.uv[geom.faces[:, corner]]), to_srgb8(mesh.face_colors))
    assert geom.visual.material.metallicFactor == 0.0
    x, y, z = (mesh.vertices[mesh.faces].reshape(-1, 3) * 1e-3).T  # glTF: metres, +y up
    np.testing.assert_allclose(geom.vertices[geom.faces].reshape(-1, 3), np.column_stack([x, z, -y]), atol=1e-8)
    assert geom.volume == pytest.approx(mesh.trimesh().volume * 1e-9, rel=1e-6)  # m^3, positive: normals outward


def read_3mf(path):
    """lib3mf's reading of a 3MF: the model, its one mesh object, vertices (V, 3), faces (F, 3) and
    the triangle properties (resource id (F,), property ids (F, 3))."""
    import lib3mf

    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    reader = model.QueryReader("3mf")
    reader.SetStrictModeActive(True)
    reader.ReadFromFile(str(path))
    assert reader.GetWarningCount() == 0
    assert model.GetUnit() == lib3mf.ModelUnit.MilliMeter
    objects = model.GetMeshObjects()
    assert objects.Count() == 1 and objects.MoveNext()
    obj = objects.GetCurrentMeshObject()
    assert obj.IsManifoldAndOriented()
    vertices = np.array([v.Coordinates[:] for v in obj.GetVertices()])
    faces = np.array([t.Indices[:] for t in obj.GetTriangleIndices()])
    props = obj.GetAllTriangleProperties()
    return model, vertices, faces, np.array([p.ResourceID for p in props]), np.array([p.PropertyIDs[:] for p in props])


def build_placement(model) -> np.ndarray:
    """The translation (3,) mm of a 3MF's one build item, whose transform moves nothing else."""
    items = model.GetBuildItems()
    assert items.Count() == 1 and items.MoveNext()
    fields = np.array([row[:] for row in items.GetCurrent().GetObjectTransform().Fields])
    np.testing.assert_array_equal(fields[:3], np.eye(3))
    return fields[3]


def test_3mf_colour_group_round_trip(design, printer, mesh, tmp_path):
    model, vertices, faces, resource, ids = read_3mf(written(design, printer, "3mf", tmp_path)["design.3mf"])
    np.testing.assert_allclose(vertices, mesh.vertices, atol=1e-5)
    placed = vertices + build_placement(model)  # on the tray: the positive octant, the bottom on z = 0
    np.testing.assert_allclose(placed.min(axis=0), 0.0, atol=1e-6)
    assert mesh.vertices[:, 2].min() == -printer.base_thickness_mm  # (the design's frame: the plate's top at 0)
    np.testing.assert_array_equal(faces, mesh.faces)
    (group_id,) = np.unique(resource)
    group = model.GetColorGroupByID(int(group_id))
    assert (ids == ids[:, :1]).all()  # one colour per triangle
    colours = np.array([(c.Red, c.Green, c.Blue, c.Alpha) for c in map(group.GetColor, ids[:, 0].tolist())])
    np.testing.assert_array_equal(colours[:, :3], to_srgb8(mesh.face_colors))
    assert (colours[:, 3] == 255).all()
    assert group.GetCount() == len(np.unique(to_srgb8(mesh.face_colors), axis=0))


def test_3mf_with_a_frame_is_placed_in_the_positive_octant(design, printer, tmp_path):
    """The frame reaches below x = 0 and y = 0 in the design's coordinates; the build item moves the
    whole print onto the tray."""
    (path,) = [p for p in export(design, printer, "3mf", tmp_path, border_mm=1.0) if p.name == "design.3mf"]
    model, vertices, *_ = read_3mf(path)
    np.testing.assert_allclose(vertices.min(axis=0), [-1.0, -1.0, -printer.base_thickness_mm], atol=1e-5)
    np.testing.assert_allclose(build_placement(model), [1.0, 1.0, printer.base_thickness_mm], atol=1e-5)


def test_no_wall_vanishes_in_float32_on_a_printer_without_layers(tmp_path):
    """Bars 1e-8 mm apart on the ideal printer: in float32 (3MF, PLY, GLB) their walls had zero
    area, 212 of 404 triangles; on the 0.1 micron grid the bars are one height and have none."""
    rng = np.random.default_rng(0)
    heights = 3.0 + rng.uniform(0.0, 1e-8, (6, 6))
    heights[2, 3] += 0.01  # and one wall that stays
    ideal = load_printer("ideal")
    (path,) = [p for p in export(Design(heights, rng.uniform(0, 1, (6, 6, 3)), 0.5), ideal, "3mf", tmp_path)
               if p.name == "design.3mf"]
    _, vertices, faces, *_ = read_3mf(path)
    corners = vertices[faces].astype(np.float32).astype(np.float64)
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1) / 2
    assert area.min() > 1e-3 and (np.abs(vertices[:, 2] - 3.01) < 1e-6).sum() == 4


def test_3mf_texture_round_trip(design, printer, mesh, tmp_path):
    import lib3mf

    model, vertices, faces, resource, ids = read_3mf(written(design, printer, "3mf", tmp_path)["design-texture.3mf"])
    np.testing.assert_allclose(vertices, mesh.vertices, atol=1e-5)
    np.testing.assert_allclose((vertices + build_placement(model)).min(axis=0), 0.0, atol=1e-6)
    np.testing.assert_array_equal(faces, mesh.faces)
    (group_id,) = np.unique(resource)
    group = model.GetTexture2DGroupByID(int(group_id))
    texture = group.GetTexture2D()
    assert texture.GetContentType() == lib3mf.TextureType.PNG
    image = np.asarray(Image.open(io.BytesIO(bytes(texture.GetAttachment().WriteToBuffer()))).convert("RGB"))
    expected = to_srgb8(mesh.face_colors)
    for corner in range(3):
        uv = np.array([(c.U, c.V) for c in map(group.GetTex2Coord, ids[:, corner].tolist())])
        np.testing.assert_array_equal(sample(image, uv), expected)


def test_obj_texture_round_trip(design, printer, mesh, tmp_path):
    files = written(design, printer, "obj", tmp_path)
    assert set(files) == {"design.obj", "design.mtl", "design.png", "design-palette.obj", "design-palette.mtl"}
    assert "map_Kd design.png" in files["design.mtl"].read_text()
    back = trimesh.load(files["design.obj"], process=False)  # splits vertices by texture coordinate
    np.testing.assert_allclose(back.vertices[back.faces], mesh.vertices[mesh.faces], atol=1e-5)
    image = np.asarray(Image.open(files["design.png"]).convert("RGB"))
    np.testing.assert_array_equal(np.asarray(back.visual.material.image.convert("RGB")), image)
    expected = to_srgb8(mesh.face_colors)
    for corner in range(3):
        np.testing.assert_array_equal(sample(image, back.visual.uv[back.faces[:, corner]]), expected)
    # a viewer sampling with (w - 1)-scaled texel positions (trimesh) still gets each face's colour
    np.testing.assert_array_equal(back.visual.to_color().vertex_colors[back.faces[:, 0], :3], expected)


def parse_obj(text):
    """Vertices (V, 3), faces (F, 3) 0-based, and the material of each face, of an OBJ without
    texture coordinates."""
    vertices, faces, materials, current = [], [], [], None
    for line in text.splitlines():
        key, *rest = line.split() or [""]
        if key == "v":
            vertices.append([float(x) for x in rest])
        elif key == "f":
            faces.append([int(x) - 1 for x in rest])
            materials.append(current)
        elif key == "usemtl":
            (current,) = rest
    return np.array(vertices), np.array(faces), materials


def parse_mtl(text):
    """``Kd`` of each material of an MTL."""
    kd, name = {}, None
    for line in text.splitlines():
        key, *rest = line.split() or [""]
        if key == "newmtl":
            (name,) = rest
        elif key == "Kd":
            kd[name] = np.array([float(x) for x in rest])
    return kd


def test_obj_palette_round_trip(design, printer, mesh, tmp_path):
    files = written(design, printer, "obj", tmp_path)
    text = files["design-palette.obj"].read_text()
    assert "mtllib design-palette.mtl" in text
    vertices, faces, materials = parse_obj(text)
    np.testing.assert_allclose(vertices, mesh.vertices, atol=1e-5)
    nearest = nearest_palette_names(mesh.face_colors, printer)
    assert len(set(nearest)) > 1
    # faces are grouped by material: sort both sides the same way to compare
    assert sorted(zip(materials, map(tuple, faces.tolist()))) == sorted(zip(nearest, map(tuple, mesh.faces.tolist())))
    kd = parse_mtl(files["design-palette.mtl"].read_text())
    assert set(kd) == set(nearest)
    for name, value in kd.items():
        np.testing.assert_array_equal(np.round(value * 255), to_srgb8(np.array(printer.palette[name])))


def test_palette_indices_pick_each_palette_colour_itself(printer):
    itself = palette_indices(printer.primaries, printer.primaries)
    np.testing.assert_array_equal(itself, np.arange(len(printer.palette)))
    near_cyan = np.array([[[0.05, 0.9, 0.95]]])
    assert palette_indices(near_cyan, printer.primaries).shape == (1, 1)
    assert list(printer.palette)[palette_indices(near_cyan, printer.primaries)[0, 0]] == "cyan"


def test_obj_material_names_without_spaces(design, printer, tmp_path):
    spaced = dataclasses.replace(printer, palette={**printer.palette, "light grey": (0.5, 0.5, 0.5)})
    with pytest.raises(InputError, match="palette.light grey: an OBJ material name"):
        export(design, spaced, "obj", tmp_path)
    assert not any(tmp_path.iterdir())


def parse_wrl(text):
    """Points (V, 3), faces (F, 3) and per-face colours (F, 3) of our VRML IndexedFaceSet."""
    assert text.startswith("#VRML V2.0 utf8\n") and "colorPerVertex FALSE" in text
    assert "colorIndex" not in text  # colours apply to the faces in order

    def block(pattern):
        return np.array(re.search(pattern + r"\s*\[([^\]]*)\]", text).group(1).replace(",", " ").split(), dtype=float)

    points = block(r"point").reshape(-1, 3)
    index = block(r"coordIndex").astype(int).reshape(-1, 4)
    assert (index[:, 3] == -1).all()
    return points, index[:, :3], block(r"Color \{ color").reshape(-1, 3)


def test_wrl_round_trip(design, printer, mesh, tmp_path):
    points, faces, colours = parse_wrl(written(design, printer, "wrl", tmp_path)["design.wrl"].read_text())
    np.testing.assert_allclose(points, mesh.vertices, atol=1e-5)
    np.testing.assert_array_equal(faces, mesh.faces)
    np.testing.assert_array_equal(np.round(colours * 255), to_srgb8(mesh.face_colors))


def test_border_frames_the_grid_in_the_base_colour(design, printer, tmp_path):
    plain = printable_mesh(design, printer)
    framed = printable_mesh(design, printer, border_mm=1.0)
    assert check_closed(framed) == []
    lo, hi = framed.trimesh().bounds
    np.testing.assert_allclose(lo, plain.trimesh().bounds[0] - [1, 1, 0])
    np.testing.assert_allclose(hi, plain.trimesh().bounds[1] + [1, 1, 0])  # as tall as the tallest bar
    centroids = framed.vertices[framed.faces].mean(axis=1)
    outside = (centroids[:, 0] < 0) | (centroids[:, 1] < 0)  # on the frame's -x and -y sides
    assert outside.any()
    np.testing.assert_array_equal(framed.face_colors[outside], np.tile(printer.palette["white"], (outside.sum(), 1)))
    back = trimesh.load(export(design, printer, "ply", tmp_path, border_mm=1.0)[0], process=False)
    assert back.is_watertight and back.body_count == 1
    for bad in (-1.0, float("nan"), "1"):  # checked before the printability checks use it
        with pytest.raises(InputError, match="^border_mm: "):
            printable_mesh(design, printer, border_mm=bad)


@pytest.mark.parametrize("fmt, file, name", [("obj", "design.obj", "café 日本"), ("obj", "design-palette.mtl", "blancé"),
                                             ("wrl", "design.wrl", "café 日本")])
def test_text_formats_are_utf8_whatever_the_locale(design, tmp_path, fmt, file, name):
    """The printer's and the palette's names go into the OBJ, MTL and VRML headers as UTF-8 (VRML
    declares it), also where the locale's encoding is ASCII."""
    profile = tmp_path / "named.toml"
    text = (PRINTERS / "fdm-4color.toml").read_text(encoding="utf-8")
    profile.write_text(text.replace('name = "fdm-4color"', 'name = "café 日本"').replace("\nwhite =", '\n"blancé" =', 1),
                       encoding="utf-8")
    path = tmp_path / "d.npz"
    save(design, path)
    env = {**os.environ, "LC_ALL": "C", "LANG": "C", "PYTHONUTF8": "0", "PYTHONCOERCECLOCALE": "0"}
    subprocess.run([sys.executable, "-m", "vdinv", "export", str(path), "--printer", str(profile), "--format", fmt,
                    "--out", str(tmp_path / "out")], env=env, check=True, capture_output=True)
    assert name in (tmp_path / "out" / file).read_bytes().decode("utf-8")  # a palette's material, a header's printer


def test_unknown_format(design, printer, tmp_path):
    with pytest.raises(InputError, match="--format: unknown format 'stl'; valid: 3mf, obj, wrl, ply, glb"):
        export(design, printer, "stl", tmp_path)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("kwargs, message", [
    (dict(n=700), "build volume"), (dict(top=300.0), "height: tallest bar 300.000 mm, printer maximum 254.8 mm"), (dict(pitch=0.1), "feature size"),
])
def test_unprintable_designs_are_refused_and_nothing_is_written(tmp_path, capsys, kwargs, message, fmt):
    n, top, pitch = kwargs.get("n", 4), kwargs.get("top", 2.0), kwargs.get("pitch", 0.5)
    path = tmp_path / "d.npz"
    save(Design(np.full((1, n), top), np.full((1, n, 3), 0.5), pitch), path)
    out = tmp_path / "out"
    assert main(["export", str(path), "--printer", "fdm-4color", "--format", fmt, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("fmt, blocked", [("obj", "design.obj"), ("3mf", "design-texture.3mf"), ("ply", "design.ply")])
def test_a_format_whose_file_cannot_be_written_leaves_none_of_its_files(design, tmp_path, capsys, fmt, blocked):
    """A folder where a file should go: exit 2 naming that file under --out, and neither the
    format's other files nor a temporary file are left (a set's files appear together)."""
    path = tmp_path / "d.npz"
    save(design, path)
    out = tmp_path / "out"
    (out / blocked).mkdir(parents=True)
    assert main(["export", str(path), "--printer", "polyjet-j850", "--format", fmt, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"vdinv export: error: --out: {out / blocked}: Is a directory", err
    assert [p.name for p in out.iterdir()] == [blocked]


def test_cli_export_lists_every_file_and_checks_the_border(design, tmp_path, capsys):
    path = tmp_path / "d.npz"
    save(design, path)
    out = tmp_path / "out"
    assert main(["export", str(path), "--printer", "polyjet-j850", "--format", "obj", "--border-mm", "1.0",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert {p.name for p in out.iterdir()} == {"design.obj", "design.mtl", "design.png", "design-palette.obj",
                                               "design-palette.mtl"}
    assert sum(w.startswith(str(out)) for w in printed) == 5
    run = tmp_path / "a-run"  # a vdinv run folder stands for its design, as for predict, check and finetune
    (run / "design").mkdir(parents=True)
    save(design, run / "design" / "design.npz")
    assert main(["export", str(run), "--printer", "polyjet-j850", "--format", "ply", "--out", str(tmp_path / "r")]) == 0
    assert main(["printability", str(run), "--printer", "polyjet-j850"]) == 0
    capsys.readouterr()
    assert main(["export", str(path), "--printer", "fdm-4color", "--format", "ply", "--border-mm", "0.2",
                 "--out", str(tmp_path / "thin")]) == 2  # a frame narrower than one extrusion
    fdm = load_printer("fdm-4color")
    widest = (min(fdm.build_volume_mm[:2]) - 3.0) / 2  # the grid is 6 x 5 bars of 0.5 mm
    assert capsys.readouterr().err.strip() == (
        f"vdinv export: error: --border-mm: frame 0.2 mm wide, minimum feature {fdm.min_feature_mm:g} mm: give 0 "
        f"(no frame) or {fdm.min_feature_mm:g} to {widest:.2f} mm (printer fdm-4color)")
    assert main(["export", str(path), "--printer", "fdm-4color", "--format", "ply", "--border-mm", "1000",
                 "--out", str(tmp_path / "wide")]) == 2  # a frame wider than the bed
    err = capsys.readouterr().err
    assert "--border-mm: 2003.000 x 2002.500" in err and f"does not fit; a frame fits up to {widest:.2f} mm wide" in err
    assert not (tmp_path / "thin").exists() and not (tmp_path / "wide").exists()
