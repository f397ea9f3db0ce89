"""The Mitsuba scene dict as a pure function: contents checked without rendering."""

import numpy as np
import pytest

from mitsuba_cases import random_design, scene
from vdinv.exports import printable_mesh
from vdinv.gamut import gamut_map
from vdinv.materials import integrator, shell_colors, surface_bsdf
from vdinv.mitsuba_env import mitsuba
from vdinv.mitsuba_scene import scene_dict
from vdinv.printers import load_printer
from vdinv.scenes import LightingSpec


@pytest.fixture(scope="module")
def mi():
    return mitsuba()


@pytest.mark.parametrize("tier", ["albedo", "surface", "volume"])
def test_the_dict_holds_the_printable_mesh_the_sensors_and_the_lights(mi, tier):
    design, printer = random_design(), load_printer("fdm-4color")  # a small gamut: colours move into it
    d = scene_dict(design, scene("orthographic", "perspective"), printer, tier, spp=8)
    assert set(d) == {"type", "integrator", "design", "environment", "view_0", "view_1"}
    assert d["integrator"] == integrator(tier)
    assert d["view_0"]["type"] == "orthographic" and d["view_1"]["type"] == "perspective"
    assert d["view_1"]["fov"] == 15.0 and d["view_1"]["fov_axis"] == "x"
    assert d["view_1"]["film"]["rfilter"] == {"type": "box"} and d["view_1"]["sampler"]["sample_count"] == 8
    mesh = printable_mesh(design, printer)
    params = mi.traverse(d["design"])
    np.testing.assert_allclose(np.array(params["vertex_positions"]).reshape(-1, 3), mesh.vertices, atol=1e-5)
    colours = np.array(params["face_color"]).reshape(-1, 3)
    if tier == "surface":  # lateral bleed mixes neighbours (the FDM profile has none: take the PolyJet one)
        polyjet = load_printer("polyjet-j850")
        d = scene_dict(design, scene("orthographic", "perspective"), polyjet, tier, spp=8)
        colours = np.array(mi.traverse(d["design"])["face_color"]).reshape(-1, 3)
        assert not np.allclose(colours, printable_mesh(design, polyjet).face_colors, atol=1e-3)
        assert colours.min() >= 0 and colours.max() <= 1
    else:  # as the printer reproduces them: in its gamut
        np.testing.assert_allclose(colours, gamut_map(mesh.face_colors, printer.primaries), atol=1e-6)
        assert not np.allclose(colours, mesh.face_colors, atol=1e-3)


def test_sensors_follow_the_view_conventions(mi):
    d = scene_dict(random_design(), scene("perspective", "top-down"), load_printer("ideal"), "albedo", spp=1)
    for key, az, el, dist in (("view_0", 200.0, 55.0, 40.0), ("view_1", -70.0, 90.0, 30.0)):
        m = np.array(d[key]["to_world"].matrix)
        phi, e = np.radians(az), np.radians(el)
        forward = np.array([np.cos(phi) * np.cos(e), np.sin(phi) * np.cos(e), -np.sin(e)])
        np.testing.assert_allclose(m[:3, 2], forward, atol=1e-6)  # the camera looks along +z
        np.testing.assert_allclose(m[:3, 3], np.array([2.0, 1.5, 0.0]) - dist * forward, atol=1e-5)
        # Mitsuba's camera x axis is the image's left: the view's right is -x
        np.testing.assert_allclose(-m[:3, 0], [np.sin(phi), -np.cos(phi), 0.0], atol=1e-6)


def test_area_lighting(mi):
    lighting = LightingSpec(kind="area", azimuth_deg=0.0, elevation_deg=60.0, distance_mm=100.0, size_mm=50.0,
                            ambient=0.2)
    d = scene_dict(random_design(), scene("perspective", lighting=lighting), load_printer("ideal"), "surface", spp=1)
    assert d["light"]["emitter"]["type"] == "area"
    assert d["environment"]["radiance"]["value"] == [0.2, 0.2, 0.2]
    centre = np.array(d["light"]["to_world"].matrix)[:3, 3]
    np.testing.assert_allclose(centre, [2.0 - 50.0, 1.5, 100.0 * np.sin(np.radians(60.0))], atol=1e-4)


def test_material_tiers_take_the_profile():
    printer = load_printer("polyjet-j850")
    s = surface_bsdf("surface", printer.surface.roughness, printer.surface.ior, body_scale=1.078)
    assert s["type"] == "roughplastic" and s["int_ior"] == 1.5 and s["alpha"] == 0.08 and not s["nonlinear"]
    assert s["diffuse_reflectance"] == {"type": "face_color", "scale": 1.078}
    assert surface_bsdf("surface", 0.1, 1.0)["type"] == "diffuse"  # no interface without an index step
    assert surface_bsdf("volume", 0.08, 1.5)["type"] == "roughdielectric"
    assert surface_bsdf("volume", 0.0, 1.5)["type"] == "dielectric"
    assert integrator("volume")["max_depth"] == -1


def test_a_white_print_returns_the_light_of_the_sky_in_the_surface_tier(mi):
    """A white furnace: every face of ridges 2 mm tall, every third bar, in colour 1 on PolyJet's
    surface tier under the uniform sky renders at the white reference's level, inter-reflections
    between the ridges included: the object's mean within 0.97 and 1.01 (measured: 0.997 and 0.990
    in the two views, 256 spp) and no pixel above 1.25 (1.05 and 1.08). Mitsuba's principled BSDF,
    the surface tier's until session 28, adds its specular lobe to a full diffuse one: the same
    print renders above 1.05 there (measured: 1.10 and 1.11, pixels up to 2.2)."""
    from dataclasses import replace

    from vdinv.designs import Design
    from vdinv.materials import FACE_COLOR
    from vdinv.mitsuba_render import render_view
    from vdinv.mitsuba_scene import mesh_shape, object_dict, printed_object

    printer = load_printer("polyjet-j850")
    heights = np.zeros((6, 8))
    heights[:, ::3] = 2.0
    obj = printed_object(Design(heights, np.ones((6, 8, 3)), 0.5), printer, "surface")
    obj = replace(obj, colors=np.ones_like(obj.colors))  # the plate's too
    resin = object_dict(obj, scene("orthographic", "perspective"), printer, spp=16)
    principled = {**resin, "design": mesh_shape(obj, {"type": "principled", "base_color": FACE_COLOR, "eta": 1.5,
                                                      "roughness": np.sqrt(0.08), "metallic": 0.0})}
    for d, check in ((resin, lambda mean: 0.97 <= mean <= 1.01), (principled, lambda mean: mean > 1.05)):
        mi_scene = mi.load_dict(d)
        for i in range(2):
            rendered = render_view(mi_scene, i, 256, 1)
            covered = rendered.rgb[rendered.alpha > 0.999]
            assert check(covered.mean()), (d is resin, i, covered.mean())
            assert d is principled or covered.max() <= 1.25, (i, covered.max())


def test_face_means_average_each_faces_printed_triangles():
    """Without bleed each face's mean is its own (gamut-mapped) colour; with it, the area-weighted
    mean of its bled triangles, and a wall hidden by a neighbour as tall keeps its own colour."""
    from vdinv.mitsuba_scene import printed_object

    design = random_design()
    design.heights[2, 3] = design.heights[2, 4] = 1.5  # (2, 3)'s +x wall and (2, 4)'s -x wall: no triangle
    polyjet = load_printer("polyjet-j850")
    flat = printed_object(design, polyjet, "albedo")
    np.testing.assert_allclose(flat.face_means(), flat.faces, atol=1e-12)
    bled = printed_object(design, polyjet, "surface")
    means = bled.face_means()
    for hidden in ((2, 3, 2), (2, 4, 1)):
        assert means[hidden].tolist() == bled.faces[hidden].tolist()
    mesh, code = bled.mesh, (1 * 8 + 5) * 5 + 0  # bar (1, 5)'s top
    tri = mesh.vertices[mesh.faces[mesh.face_sources == code]]
    areas = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    want = areas @ bled.colors[mesh.face_sources == code] / areas.sum()
    np.testing.assert_allclose(means[1, 5, 0], want, rtol=1e-12)
    assert np.abs(means - bled.faces).max() > 0.05  # the bleed moved them


def test_the_colour_shell_follows_the_exposed_faces():
    heights = np.array([[1.0, 0.0], [0.5, 2.0]])  # (iy, ix)
    faces = np.broadcast_to((np.arange(5) / 5.0)[:, None], (2, 2, 5, 3)).copy()  # face k has grey k/5
    base = np.ones(3)
    c = shell_colors(heights, faces, 0.5, 1.0, base, 0.1, 0.125)  # (z, y, x, 3), 4 voxels per bar
    assert c.shape == (24, 8, 8, 3)
    z = lambda mm: int((mm + 1.0) / 0.125)  # noqa: E731
    np.testing.assert_allclose(c[z(1.5), 5, 4], 0.2)  # bar (1, 1), just inside its exposed -x wall
    np.testing.assert_allclose(c[z(1.5), 7, 5], 0.8)  # ... at the grid's +y edge: its +y wall
    np.testing.assert_allclose(c[z(1.94), 5, 5], 0.0)  # just under its top
    np.testing.assert_allclose(c[z(0.3), 5, 5], 1.0)  # deep inside: the white core
    np.testing.assert_allclose(c[z(-0.5), 2, 2], 1.0)  # the plate
    np.testing.assert_allclose(c[z(-0.5), 2, 0], 0.2)  # its -x side continues bar (0, 0)'s -x wall
    np.testing.assert_allclose(c[z(-0.5), 7, 6], 0.8)  # its +y side, bar (1, 1)'s +y wall
    np.testing.assert_allclose(c[z(-0.94), 2, 1], 1.0)  # nearer the bottom than the side: the base colour
    np.testing.assert_allclose(c[z(-0.06), 1, 5], 0.0)  # the plate's top under a bar of height 0 is its top
