"""The surface tier's gloss in the lit analytic model (vdinv.gloss): the lobes against Fresnel and
against a plain diffuser, open faces, and mirror rays against the brute-force caster."""

import numpy as np
import pytest
from raycast3d import cast
from scipy.stats import qmc

from vdinv.cameras import View, frame
from vdinv.gloss import MIRROR_SAMPLES, glossy_faces, lobes
from vdinv.shading import SOBOL_SEED, SkyShading, face_geometry

PITCH = 0.5


def test_the_lobes_of_a_glossy_resin_and_of_a_plain_diffuser():
    """PolyJet's resin (GGX alpha 0.08, ior 1.5): head-on the specular lobe reflects Fresnel's
    ((n - 1) / (n + 1))^2 = 0.04 within 3%, more towards grazing, and the two lobes of a white body
    return all the light, ``D + S`` within 0.01 of 1 up to 60 degrees (measured: 1.000 and 0.996;
    the body scale makes it so), and at least 0.93 at 80 (0.952: the rough interface's own loss at
    grazing), never above 1. ior 1 is Mitsuba's plain diffuse: exactly 1 and 0."""
    resin = lobes(0.08, 1.5)
    diffuse, specular = resin.at(np.cos(np.radians([0.0, 60.0, 80.0])))
    assert specular[0] == pytest.approx(0.04, rel=0.03)
    assert specular[0] < specular[1] < specular[2] < 0.5
    np.testing.assert_allclose((diffuse + specular)[:2], 1.0, atol=0.01)
    assert 0.93 <= diffuse[2] + specular[2] and np.all(resin.diffuse + resin.specular <= 1.0 + 1e-3)
    plain = lobes(0.3, 1.0)
    np.testing.assert_array_equal(plain.diffuse, 1.0)
    np.testing.assert_array_equal(plain.specular, 0.0)


def _view(azimuth, elevation, projection="orthographic"):
    return View(azimuth_deg=azimuth, elevation_deg=elevation, projection=projection, resolution=(16, 16),
                extent_mm=4.0, distance_mm=30.0, fov_deg=20.0)


def test_an_open_plate_shows_the_lobes_at_its_angle():
    """A flat plate's tops see only the sky along their mirror direction: each shows ``D B + S``
    at the view's angle, in orthographic and perspective views (there, each top its own angle)."""
    heights = np.zeros((4, 5))
    b = np.random.default_rng(0).uniform(0.1, 0.9, heights.shape + (5, 3))
    table, resin = lobes(0.08, 1.5), SkyShading(roughness_alpha=0.08, ior=1.5)
    for view, facing in ((_view(30.0, 35.0), (slice(None), 0, 1)), (_view(200.0, 60.0, "perspective"),
                                                                    (slice(None), -1, 2))):
        shown = glossy_faces(heights, PITCH, b, view, resin)
        corner, e1, e2, normal, _ = face_geometry(heights, PITCH)
        centre = (corner + 0.5 * (e1 + e2))[0::5]
        f = frame(view, (5 * PITCH, 4 * PITCH))
        d = centre - f.back(view.distance_mm) if view.projection == "perspective" else f.forward + 0 * centre
        cos = -d[:, 2] / np.linalg.norm(d, axis=1)
        diffuse, specular = table.at(cos)
        tops = b[:, :, 0].reshape(-1, 3)
        np.testing.assert_allclose(shown[:, :, 0].reshape(-1, 3), diffuse[:, None] * tops + specular[:, None],
                                   rtol=1e-12)
        inner = np.ones(heights.shape + (5,), bool)
        inner[:, :, 0] = inner[:, 0, 1] = inner[:, -1, 2] = inner[0, :, 3] = inner[-1, :, 4] = False
        np.testing.assert_array_equal(shown[inner], b[inner])  # no walls inside a flat plate
        assert np.all(shown[facing] > b[facing])  # the plate's side facing the view: its gloss on top



def test_a_walls_mirror_rays_meet_the_faces_the_brute_force_caster_finds():
    """Between two tall bars, the wall that a view from -x sees reflects, downwards, the facing wall
    and the floor, and the floor reflects that wall: every face shows ``D B + S M`` with ``M`` the
    mean radiosity of what its mirror rays meet according to the reference caster (the sky's 1
    where they meet nothing)."""
    heights = np.array([[3.0, 0.0, 0.0, 2.5, 0.5]])
    b = np.random.default_rng(1).uniform(0.1, 0.9, heights.shape + (5, 3))
    view = _view(0.0, 30.0)
    table = lobes(0.08, 1.5)
    shown = glossy_faces(heights, PITCH, b, view, SkyShading(roughness_alpha=0.08, ior=1.5))
    corner, e1, e2, normal, exposed = face_geometry(heights, PITCH)
    forward = frame(view, (5 * PITCH, PITCH)).forward
    u = qmc.Sobol(2, scramble=True, seed=SOBOL_SEED).random(MIRROR_SAMPLES)
    nothing = 5 * heights.size
    labels = np.arange(nothing, dtype=float).reshape(1, 5, 5, 1)
    checked = 0
    for face in np.flatnonzero(exposed):
        n = normal[face]
        cos = -forward @ n
        mirror = forward + 2.0 * cos * n
        origins = corner[face] + u[:, :1] * e1[face] + u[:, 1:] * e2[face] + 1e-7 * n
        met = cast(heights, labels, PITCH, origins, np.tile(mirror, (MIRROR_SAMPLES, 1)), [nothing], 0.0,
                   [nothing])[:, 0].astype(int)
        radiance = np.where((met < nothing)[:, None], b.reshape(-1, 3)[np.minimum(met, nothing - 1)], 1.0).mean(0)
        diffuse, specular = table.at(np.array([cos]))
        np.testing.assert_allclose(shown.reshape(-1, 3)[face], diffuse * b.reshape(-1, 3)[face] + specular * radiance,
                                   rtol=1e-12)
        checked += np.any(met < nothing)
    assert checked >= 3  # bar 3's -x wall and the two floor cells in front of it reflect other faces


def test_the_plate_side_under_a_border_bar_of_no_height_is_glossy_too():
    """The plate's side continues a border bar's outer wall: with the bar at height 0 that wall
    has no area of its own, yet it shows the lobes and the sky as it does at 1e-4 mm."""
    heights = np.full((3, 4), 1.0)
    heights[:, 0] = 0.0
    b = np.full(heights.shape + (5, 3), 0.3)
    resin = SkyShading(roughness_alpha=0.08, ior=1.5)
    for view in (_view(0.0, 30.0), _view(20.0, 30.0, "perspective")):
        flat = glossy_faces(heights, PITCH, b, view, resin)[:, 0, 1]
        raised = heights.copy()
        raised[:, 0] = 1e-4
        np.testing.assert_allclose(flat, glossy_faces(raised, PITCH, b, view, resin)[:, 0, 1], atol=1e-4)
        diffuse, specular = lobes(0.08, 1.5).at(np.array(np.cos(np.radians(30.0))))  # the wall's angle, orthographic
        assert np.all(np.abs(flat - (0.3 * diffuse + specular)) < 0.01)  # the lobes at about its angle, under the sky
        assert np.all(flat > 0.3 + 0.02)  # the specular lobe's sky shows: not the matte 0.3
