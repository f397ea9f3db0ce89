"""Small scenes and designs shared by the Mitsuba tests (scenarios as data)."""

from dataclasses import replace

import numpy as np

from vdinv.cameras import frame
from vdinv.designs import Design
from vdinv.scenes import GridSpec, Scene, ViewSpec
from vdinv.targets import TargetSpec

BLACK = TargetSpec(color=(0.0, 0.0, 0.0))
VIEWS = {
    "orthographic": ViewSpec(azimuth_deg=30.0, elevation_deg=40.0, projection="orthographic", extent_mm=8.0,
                             resolution=(32, 24), target=BLACK),
    "perspective": ViewSpec(azimuth_deg=200.0, elevation_deg=55.0, projection="perspective", distance_mm=40.0,
                            fov_deg=15.0, resolution=(32, 32), target=BLACK),
    "top-down": ViewSpec(azimuth_deg=-70.0, elevation_deg=90.0, projection="perspective", distance_mm=30.0,
                         fov_deg=15.0, resolution=(24, 24), target=BLACK),
}
GRID_MM = (4.0, 3.0)  # the designs' footprint: 8 x 6 bars of 0.5 mm


def _moved(spec: ViewSpec, along_mm: float) -> ViewSpec:
    """``spec`` with its look-at point moved ``along_mm`` along its viewing direction, away from
    the grid's centre: the same picture from farther back (negative) or nearer (positive)."""
    f = frame(spec.camera(), GRID_MM)
    return replace(spec, target_mm=tuple(float(v) for v in f.target + along_mm * f.forward))


# a moved look-at point: the print 70 mm from a portrait perspective's eye, and 60 mm in front of
# an orthographic view's look-at point (the clipping planes must reach both)
VIEWS["portrait-far"] = _moved(ViewSpec(azimuth_deg=120.0, elevation_deg=35.0, projection="perspective",
                                        distance_mm=10.0, fov_deg=12.0, resolution=(24, 40), target=BLACK), -60.0)
VIEWS["orthographic-near"] = _moved(ViewSpec(azimuth_deg=301.0, elevation_deg=25.0, projection="orthographic",
                                             extent_mm=8.0, resolution=(40, 24), target=BLACK), 60.0)


def random_design(ny=6, nx=8, seed=1, top=2.0):
    rng = np.random.default_rng(seed)
    return Design(rng.uniform(0, top, (ny, nx)), rng.uniform(0, 1, (ny, nx, 3)), 0.5,
                  rng.uniform(0, 1, (ny, nx, 5, 3)))


def scene(*names, ny=6, nx=8, **kwargs):
    return Scene(name="test", grid=GridSpec(nx=nx, ny=ny, pitch_mm=0.5, max_height_mm=2.0, colors="faces"),
                 views=tuple(VIEWS[n] for n in names), **kwargs)
