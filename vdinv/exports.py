"""Printable files of a design: the closed coloured mesh in the formats printers and viewers take.

Heights are snapped to the printer's layers and the plate is the printer's base thickness; a
design the printer cannot make (larger than the build volume, taller than its maximum, bars under
its minimum feature) is refused before anything is written, and a format's files appear together
or not at all (:func:`vdinv.io.file_set`), the files that others reference (textures, materials)
before the files that reference them. Coordinates are in mm with z up in every format but GLB,
which glTF 2.0 defines in metres with y up; every triangle has one colour.

Colour encodings, as each format expects:

- 3MF (``design.3mf``: a colour group; ``design-texture.3mf``: a PNG texture with a texture
  coordinate group), PLY face colours, the OBJ texture ``design.png``: 8-bit sRGB-encoded;
- OBJ+MTL palette variant (``design-palette.obj``): ``Kd`` is the sRGB-encoded palette colour as
  floats ``n / 255`` (the 8-bit values of the other formats), as viewers and slicers show it;
- VRML 2.0 (``design.wrl``): one ``Color`` per face, sRGB-encoded floats ``n / 255``, the display
  values Stratasys software reads;
- GLB (glTF 2.0): the same atlas as the base colour texture of a matte material (glTF reads base
  colour textures as sRGB-encoded) with a nearest-texel sampler and no mipmaps, the mesh unwelded
  (three vertices per triangle) so that each triangle takes its own colour; coordinates in metres,
  +y up (the design's +z), its -y towards +z.

Texture atlases hold one block of :data:`TEXEL_BLOCK` x :data:`TEXEL_BLOCK` texels per distinct
8-bit colour; all three corners of a triangle take the texture coordinates of its colour's centre
texel, so nearest, bilinear and half-texel-off samplers all read the exact colour.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vdinv.colorimetry import delta_e_2000
from vdinv.designs import Design
from vdinv.errors import InputError
from vdinv.imaging import to_srgb8
from vdinv.io import file_set
from vdinv.mesh import BarMesh, build_mesh
from vdinv.printability import check, printed_heights
from vdinv.printers import Printer

FORMATS = ("3mf", "obj", "wrl", "ply", "glb")
TEXEL_BLOCK = 3  # odd: the sampled texel is the block's centre, a ring of one texel guards it from its neighbours
TEXTURE_RELATIONSHIP = "http://schemas.microsoft.com/3dmanufacturing/2013/01/3dtexture"


def printable_mesh(design: Design, printer: Printer, *, border_mm: float = 0.0) -> BarMesh:
    """The mesh the printer gets, or an error naming the first fatal printability finding (as
    ``border_mm`` where only the frame makes it fatal).

    ``border_mm`` > 0 adds a frame that wide (mm) around the grid, as tall as the tallest snapped
    bar, in the base colour (the palette's white, else white)."""
    fatal = [f for f in check(design, printer, border_mm=border_mm, gamut=False) if f.fatal]
    if fatal:
        unframed = {f.check for f in check(design, printer, gamut=False) if f.fatal} if border_mm > 0 else None
        field = fatal[0].check if unframed is None or fatal[0].check in unframed else "border_mm"
        raise InputError(field, f"{fatal[0].message} (printer {printer.name})")
    return build_mesh(printed_heights(design.heights, printer), design.render_colors, design.pitch_mm,
                      base_thickness_mm=printer.base_thickness_mm, base_color=tuple(printer.base_color),
                      border_mm=border_mm)


@dataclass(frozen=True)
class Atlas:
    """A texture of the distinct colours of a mesh: ``image`` (h, w, 3) 8-bit sRGB-encoded, row 0 at
    the top; ``uv`` (k, 2) the texture coordinates of colour ``i``'s centre texel (origin at the
    image's lower left, as in OBJ and 3MF); ``index`` (F,) the colour of each face."""

    image: np.ndarray
    uv: np.ndarray
    index: np.ndarray


def _distinct_srgb8(face_colors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct 8-bit sRGB encodings (k, 3) of ``face_colors`` (F, 3) linear RGB, and which of
    them each face has (F,)."""
    colours, index = np.unique(to_srgb8(face_colors), axis=0, return_inverse=True)
    return colours, index.ravel()


def texture_atlas(face_colors: np.ndarray) -> Atlas:
    """The atlas of the distinct 8-bit sRGB encodings of ``face_colors`` (F, 3) linear RGB: a grid
    of square blocks, as close to square as whole blocks allow; blocks left over are black."""
    colours, index = _distinct_srgb8(face_colors)
    k, b = len(colours), TEXEL_BLOCK
    cols = int(np.ceil(np.sqrt(k)))
    rows = -(-k // cols)
    row, col = np.divmod(np.arange(k), cols)
    blocks = np.zeros((rows, b, cols, b, 3), np.uint8)
    blocks[row, :, col, :] = colours[:, None, None, :]
    uv = np.column_stack([(col * b + b / 2) / (cols * b), 1.0 - (row * b + b / 2) / (rows * b)])
    return Atlas(blocks.reshape(rows * b, cols * b, 3), uv, index)


def palette_indices(colors: np.ndarray, primaries: np.ndarray) -> np.ndarray:
    """Index (...) of the nearest of ``primaries`` (k, 3) to each of ``colors`` (..., 3), both
    linear RGB, by CIEDE2000 with the colour as the reference."""
    unique, inverse = np.unique(colors.reshape(-1, 3), axis=0, return_inverse=True)
    pairs = np.broadcast_shapes((len(unique), 1, 3), primaries[None].shape)
    de = delta_e_2000(np.broadcast_to(unique[:, None], pairs), np.broadcast_to(primaries[None], pairs))
    return np.argmin(de, axis=1)[inverse.ravel()].reshape(colors.shape[:-1])


def _bytes(stage, path: Path, data: bytes) -> Path:
    """Stage ``data`` for ``path`` (:func:`vdinv.io.file_set`)."""
    return stage(path, lambda tmp: tmp.write_bytes(data))


def _text(stage, path: Path, text: str) -> Path:
    """Stage ``text`` for ``path`` (:func:`vdinv.io.file_set`)."""
    return stage(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _png(image: np.ndarray) -> bytes:
    """PNG bytes of 8-bit (h, w, 3) pixels, written as they are (sRGB-encoded values stay so)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return buf.getvalue()


def _rows(fmt: str, values: np.ndarray) -> str:
    """One line per row of ``values``, formatted with ``fmt`` (printf style)."""
    buf = io.StringIO()
    np.savetxt(buf, values, fmt=fmt)
    return buf.getvalue()


def _srgb_floats(linear: np.ndarray) -> np.ndarray:
    """sRGB-encoded floats in [0, 1] of linear RGB: the 8-bit encoding over 255."""
    return to_srgb8(linear) / 255.0


def _ctypes_array(ctype, values: np.ndarray, dtype) -> object:
    """A ctypes array of ``len(values)`` packed structures ``ctype`` holding the rows of ``values``."""
    return (ctype * len(values)).from_buffer_copy(np.ascontiguousarray(values, dtype=dtype))


def _3mf(mesh: BarMesh, printer: Printer, out: Path, stage) -> tuple[Path, ...]:
    """``design.3mf`` (a colour group) and ``design-texture.3mf`` (a texture group), millimetres.
    The object keeps the design's coordinates; its build item moves it into the positive octant with
    its bottom on z = 0 (the 3MF core specification's placement on the tray)."""
    import lib3mf

    wrapper = lib3mf.get_wrapper()

    def package(properties) -> bytes:
        """The 3MF of the mesh whose triangle ``i`` has the property ``(resource, ids[i])``, where
        ``properties(model)`` adds the resource and returns ``(resource id, ids (F,))``."""
        model = wrapper.CreateModel()
        model.SetUnit(lib3mf.ModelUnit.MilliMeter)
        resource, ids = properties(model)
        obj = model.AddMeshObject()
        obj.SetName(f"vdinv design for {printer.name}")
        obj.SetGeometry(_ctypes_array(lib3mf.Position, mesh.vertices, np.float32),
                        _ctypes_array(lib3mf.Triangle, mesh.faces, np.uint32))
        obj.SetAllTriangleProperties(_ctypes_array(lib3mf.TriangleProperties, np.column_stack(
            [np.full(len(ids), resource), ids, ids, ids]), np.uint32))
        obj.SetObjectLevelProperty(resource, int(ids[0]))
        model.AddBuildItem(obj, wrapper.GetTranslationTransform(*map(float, -mesh.vertices.min(axis=0))))
        return bytes(model.QueryWriter("3mf").WriteToBuffer())

    def colour_group(model):
        colours, index = _distinct_srgb8(mesh.face_colors)
        group = model.AddColorGroup()
        ids = np.array([group.AddColor(wrapper.RGBAToColor(r, g, b, 255)) for r, g, b in colours.tolist()])
        return group.GetResourceID(), ids[index]

    def texture_group(model):
        atlas = texture_atlas(mesh.face_colors)
        attachment = model.AddAttachment("/3D/Textures/design.png", TEXTURE_RELATIONSHIP)
        attachment.ReadFromBuffer(_png(atlas.image))
        texture = model.AddTexture2DFromAttachment(attachment)
        texture.SetContentType(lib3mf.TextureType.PNG)
        texture.SetFilter(lib3mf.TextureFilter.Nearest)
        texture.SetTileStyleUV(lib3mf.TextureTileStyle.Clamp, lib3mf.TextureTileStyle.Clamp)
        group = model.AddTexture2DGroup(texture)
        ids = np.array([group.AddTex2Coord(lib3mf.Tex2Coord(u, v)) for u, v in atlas.uv.tolist()])
        return group.GetResourceID(), ids[atlas.index]

    return (_bytes(stage, out / "design.3mf", package(colour_group)),
            _bytes(stage, out / "design-texture.3mf", package(texture_group)))


def _obj(mesh: BarMesh, printer: Printer, out: Path, stage) -> tuple[Path, ...]:
    """``design.obj`` textured by ``design.png`` through ``design.mtl``, and ``design-palette.obj``
    with one ``design-palette.mtl`` material per palette colour used, named as in the profile."""
    names = list(printer.palette)
    for name in names:
        if any(c.isspace() for c in name):
            raise InputError(f"palette.{name}", "an OBJ material name cannot contain spaces")
    head = f"# vdinv design for {printer.name}, mm\n"
    vertices = _rows("v %.10g %.10g %.10g", mesh.vertices)
    f = mesh.faces + 1

    atlas = texture_atlas(mesh.face_colors)
    t = atlas.index + 1
    png = _bytes(stage, out / "design.png", _png(atlas.image))
    mtl = _text(stage, out / "design.mtl", "# texture: 8-bit sRGB-encoded\n"
                f"newmtl atlas\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nillum 1\nmap_Kd {png.name}\n")
    corners = np.column_stack([f[:, 0], t, f[:, 1], t, f[:, 2], t])
    obj = _text(stage, out / "design.obj", head + f"mtllib {mtl.name}\n" + vertices
                + _rows("vt %.10g %.10g", atlas.uv) + "usemtl atlas\n" + _rows("f %d/%d %d/%d %d/%d", corners))

    index = palette_indices(mesh.face_colors, printer.primaries)
    used = np.unique(index)
    kd = _srgb_floats(printer.primaries)
    materials = "".join(f"newmtl {names[i]}\nKa 0 0 0\nKd {kd[i, 0]:.6g} {kd[i, 1]:.6g} {kd[i, 2]:.6g}\nKs 0 0 0\n"
                        "illum 1\n" for i in used)
    palette_mtl = _text(stage, out / "design-palette.mtl", "# Kd: sRGB-encoded (8-bit value / 255)\n" + materials)
    groups = "".join(f"usemtl {names[i]}\n" + _rows("f %d %d %d", f[index == i]) for i in used)
    palette_obj = _text(stage, out / "design-palette.obj", head + "# colours: the nearest palette colour (CIEDE2000)\n"
                        f"mtllib {palette_mtl.name}\n" + vertices + groups)
    return png, mtl, obj, palette_mtl, palette_obj


def _wrl(mesh: BarMesh, printer: Printer, out: Path, stage) -> tuple[Path, ...]:
    """``design.wrl``: VRML 2.0, one IndexedFaceSet, coordinates in mm, one sRGB-encoded colour per face."""
    text = ("#VRML V2.0 utf8\n"
            f"# vdinv design for {printer.name}: coordinates in mm, one colour per face, sRGB-encoded (8-bit / 255)\n"
            "Shape {\n  appearance Appearance { material Material { } }\n  geometry IndexedFaceSet {\n"
            "    solid TRUE\n    ccw TRUE\n    convex TRUE\n    colorPerVertex FALSE\n"
            "    coord Coordinate { point [\n" + _rows("%.10g %.10g %.10g,", mesh.vertices) + "    ] }\n"
            "    coordIndex [\n" + _rows("%d %d %d -1,", mesh.faces) + "    ]\n"
            "    color Color { color [\n" + _rows("%.6g %.6g %.6g,", _srgb_floats(mesh.face_colors)) + "    ] }\n"
            "  }\n}\n")
    return (_text(stage, out / "design.wrl", text),)


def _ply(mesh: BarMesh, printer: Printer, out: Path, stage) -> tuple[Path, ...]:
    """``design.ply``: 8-bit sRGB-encoded face colours."""
    return (_bytes(stage, out / "design.ply", mesh.trimesh().export(file_type="ply")),)


GLTF_FROM_MM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]) * 1e-3  # mm, z up -> m, y up


def _glb(mesh: BarMesh, printer: Printer, out: Path, stage) -> tuple[Path, ...]:
    """``design.glb``: in metres with +y up, as glTF 2.0 requires (:data:`GLTF_FROM_MM`, a rotation
    that keeps the winding); a matte PBR material whose base colour texture is the 8-bit sRGB atlas
    (:func:`texture_atlas`), unwelded so that each triangle's corners take its colour's texel."""
    import trimesh
    from PIL import Image
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import PBRMaterial

    vertices = mesh.vertices[mesh.faces].reshape(-1, 3) @ GLTF_FROM_MM.T
    faces = np.arange(len(vertices)).reshape(-1, 3)
    atlas = texture_atlas(mesh.face_colors)
    material = PBRMaterial(baseColorTexture=Image.fromarray(atlas.image), metallicFactor=0.0, roughnessFactor=1.0)
    visual = TextureVisuals(uv=np.repeat(atlas.uv[atlas.index], 3, axis=0), material=material)
    tm = trimesh.Trimesh(vertices, faces, visual=visual, process=False)
    return (_bytes(stage, out / "design.glb", tm.export(file_type="glb", tree_postprocessor=_nearest_sampler)),)


GL_NEAREST, GL_CLAMP_TO_EDGE = 9728, 33071  # glTF sampler enums (OpenGL's)


def _nearest_sampler(tree: dict) -> None:
    """Give every texture of a glTF ``tree`` (in place) a nearest-texel sampler without mipmaps,
    clamped at the edges: a viewer then shows each face's texel as it is, at any distance."""
    tree["samplers"] = [{"magFilter": GL_NEAREST, "minFilter": GL_NEAREST, "wrapS": GL_CLAMP_TO_EDGE,
                         "wrapT": GL_CLAMP_TO_EDGE}]
    for texture in tree.get("textures", []):
        texture["sampler"] = 0


WRITERS = {"3mf": _3mf, "obj": _obj, "wrl": _wrl, "ply": _ply, "glb": _glb}


def export(design: Design, printer: Printer, fmt: str, out: Path, *, border_mm: float = 0.0) -> tuple[Path, ...]:
    """Write the files of ``fmt`` (one of :data:`FORMATS`) into ``out``; returns their paths in the
    order written. ``border_mm``: see :func:`printable_mesh`."""
    if fmt not in WRITERS:
        raise InputError("--format", f"unknown format {fmt!r}; valid: {', '.join(FORMATS)}")
    mesh = printable_mesh(design, printer, border_mm=border_mm)
    with file_set() as stage:  # the format's files appear together or not at all
        return WRITERS[fmt](mesh, printer, Path(out), stage)
