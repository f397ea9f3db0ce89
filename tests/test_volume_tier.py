"""The volume tier's colours: the boundary and half-space model of `vdinv.materials` against its
identities and against Mitsuba's volumetric path tracer, and a flat print checked in that tier."""

import numpy as np
import pytest

from vdinv.check_stage import check, settings_for
from vdinv.designs import Design
from vdinv.materials import (VOLUME_RR_DEPTH, chandrasekhar_h, diffuse_fresnel, half_space_albedo, integrator,
                             scattering_albedo, surface_bsdf)
from vdinv.mitsuba_env import mitsuba
from vdinv.printers import load_printer
from vdinv.scenes import GridSpec, Scene, ViewSpec
from vdinv.targets import TargetSpec


def test_the_h_function_meets_its_moment_identities():
    """``int H = 2 (1 - sqrt(1 - a)) / a`` for every albedo, and ``int H mu = 2 / sqrt(3)`` for
    conservative scattering (approached as ``sqrt(1 - a)``)."""
    albedos = np.array([1e-6, 0.3, 0.9, 0.999, 1 - 1e-8, 1 - 1e-12])
    mu, weights, h = chandrasekhar_h(albedos)
    np.testing.assert_allclose((weights * h).sum(axis=-1), 2 / (1 + np.sqrt(1 - albedos)), rtol=1e-12)  # (stable form)
    assert (weights * mu * h).sum(axis=-1)[-1] == pytest.approx(2 / np.sqrt(3), abs=1e-5)
    assert half_space_albedo(np.array(0.0)) == 0.0 and half_space_albedo(np.array(1 - 1e-12)) > 0.99999


def test_the_boundary_reflects_the_diffuse_light_fresnel_gives():
    r_e, r_i = diffuse_fresnel(1.5)
    assert r_e == pytest.approx(0.0918, abs=1e-4) and r_i == pytest.approx(0.5963, abs=1e-4)  # the textbook values
    assert diffuse_fresnel(1.0) == pytest.approx((0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("ior", [1.0, 1.5])
def test_scattering_albedo_inverts_the_boundary_and_the_half_space(ior):
    """A medium of the returned albedo reflects ``c / (1 - r_i + r_i c)`` on its own, which
    through the boundary is a body colour of ``c (1 - r_e)``; without a boundary simply ``c``."""
    c = np.linspace(0.0, 0.995, 60)
    albedo = scattering_albedo(c, ior)
    r_e, r_i = diffuse_fresnel(ior)
    medium = half_space_albedo(albedo)
    np.testing.assert_allclose(medium, c / (1 - r_i + r_i * c), atol=2e-4)
    np.testing.assert_allclose((1 - r_e) * (1 - r_i) * medium / (1 - r_i * medium), c * (1 - r_e), atol=2e-4)
    assert np.all(np.diff(albedo) > 0) and albedo[0] == 0.0
    assert scattering_albedo(np.array([1.0, 2.0]), ior) == pytest.approx([albedo[-1]] * 2)  # capped


def _slab_render(mi, albedo: float, printer, spp: int, rr_depth: int = 1 << 30) -> float:
    """The mean of a 45-degree view of a thick slab of the volume tier's medium (uniform albedo)
    and boundary under a uniform sky of radiance 1, with Russian roulette from interaction
    ``rr_depth`` (default: none)."""
    medium = {"type": "homogeneous", "sigma_t": 1 / printer.mean_free_path_mm,
              "albedo": {"type": "rgb", "value": [albedo] * 3}}
    slab = {"type": "cube", "to_world": mi.ScalarTransform4f().translate([0, 0, -50.0]).scale([50.0] * 3),
            "bsdf": surface_bsdf("volume", printer.surface.roughness, printer.surface.ior), "interior": medium}
    camera = {"type": "orthographic",
              "to_world": mi.ScalarTransform4f().look_at(origin=[0, -100, 100], target=[0, 0, 0], up=[0, 0, 1]),
              "film": {"type": "hdrfilm", "width": 8, "height": 8, "rfilter": {"type": "box"}, "pixel_format": "rgb"},
              "sampler": {"type": "independent", "sample_count": spp}}
    scene = mi.load_dict({"type": "scene", "integrator": integrator("volume") | {"rr_depth": rr_depth}, "slab": slab,
                          "sky": {"type": "constant", "radiance": 1.0}, "camera": camera})
    return float(np.asarray(mi.render(scene, seed=3))[..., 0].mean())


def test_a_thick_slab_in_mitsuba_reflects_the_body_colour_of_the_model():
    """Mitsuba's volpath (unbiased here: no Russian roulette) against the model: the body colour
    (the render less the boundary's own reflection, the render of an absorbing medium) of media
    of albedo 0.5 and 0.9 is the model's within 0.03; the two-flux inversion that the tier used
    before gave a mid grey (0.5) at albedo 0.889, which renders a body of 0.22."""
    mi = mitsuba()
    printer = load_printer("polyjet-j850")
    r_e, r_i = diffuse_fresnel(printer.surface.ior)
    gloss = _slab_render(mi, 0.0, printer, 256)
    for albedo in (0.5, 0.9):
        a = half_space_albedo(np.array(albedo))
        model = (1 - r_e) * (1 - r_i) * a / (1 - r_i * a)
        assert _slab_render(mi, albedo, printer, 512) - gloss == pytest.approx(model, abs=0.03)


def test_the_tiers_russian_roulette_leaves_a_bright_body_its_brightness():
    """A thick slab of body colour 0.8 (albedo 0.998) renders within 0.02 of its render without
    Russian roulette, 0.767. From volpath's default 5th interaction the roulette gave 0.674 at
    64 samples per pixel (an estimate of infinite variance: see :mod:`vdinv.materials`)."""
    mi = mitsuba()
    printer = load_printer("polyjet-j850")
    albedo = float(scattering_albedo(np.array(0.8), printer.surface.ior))
    exact = _slab_render(mi, albedo, printer, 256)
    assert exact == pytest.approx(0.767, abs=0.01)
    assert _slab_render(mi, albedo, printer, 256, VOLUME_RR_DEPTH) == pytest.approx(exact, abs=0.02)


def test_a_flat_grey_print_checks_in_the_volume_tier_close_to_its_colour(tmp_path):
    """A grey of 0.5 on the PolyJet profile renders at 0.5 (the body's 0.5 (1 - r_e) and the
    gloss), within 0.05 at 64 samples per pixel; the two-flux inversion without the boundary
    rendered it at 0.24."""
    printer = load_printer("polyjet-j850")
    view = ViewSpec(azimuth_deg=0.0, elevation_deg=60.0, projection="orthographic", extent_mm=6.0,
                    resolution=(16, 16), target=TargetSpec(color=(0.5, 0.5, 0.5)))
    scene = Scene(name="grey-slab", grid=GridSpec(nx=16, ny=16, pitch_mm=1.0, max_height_mm=1.0), views=(view,))
    design = Design(np.ones((16, 16)), np.full((16, 16, 3), 0.5), 1.0)
    check(scene, design, printer, settings_for(scene, tier="volume", spp=64), tmp_path, progress=False)
    from vdinv.imaging import read_exr

    render = read_exr(tmp_path / "views" / "view_0_render.exr")[4:12, 4:12]
    r_e, _ = diffuse_fresnel(printer.surface.ior)
    assert render.mean() == pytest.approx(0.5 * (1 - r_e) + 0.05, abs=0.05)
