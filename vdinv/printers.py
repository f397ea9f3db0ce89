"""Printer profiles (TOML): shipped ones by name (``vdinv/printers/*.toml``), user ones by path.

Lengths in mm (``mean_free_path_mm``: the resin's scattering mean free path, the volume tier's
``1 / sigma_t``; ``color_shell_mm``: how deep under each face the printer deposits its colour,
white inside); the palette holds the printable primaries as linear RGB in [0, 1]; ``sources``
says where every number comes from (a spec sheet, a measurement, or an assumption named as such).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from importlib.resources import files
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

import numpy as np

from vdinv.config import load_toml
from vdinv.errors import InputError, check_array, check_choice, check_number

TECHNOLOGIES = ("ideal", "polyjet", "fdm", "other")
MAX_FEATURE_MM = 10.0  # no printer resolves, layers or bleeds over more than this (mm): a larger value is a typo
MIN_LENGTH_MM = 1e-4  # 0.1 um: a shorter length than this is a typo (and overflows the layer and voxel counts)
MAX_LENGTH_MM = 1e6  # a kilometre: the largest build volume, scattering length or shell depth taken


@dataclass(frozen=True, kw_only=True)
class Surface:
    """The printed surface: GGX roughness (alpha) and index of refraction."""

    roughness: float = 0.1
    ior: float = 1.5

    def __post_init__(self) -> None:
        check_number("surface.roughness", self.roughness, 0.0, 1.0)
        check_number("surface.ior", self.ior, 1.0, 3.0)


@dataclass(frozen=True, kw_only=True)
class Printer:
    """A printer profile (``vdinv/printers/*.toml``): lengths in mm, palette colours linear RGB in
    [0, 1]; ``sources`` says where each number comes from."""

    name: str
    technology: str
    xy_addressability_mm: float
    layer_height_mm: float
    min_feature_mm: float
    max_height_mm: float
    base_thickness_mm: float
    build_volume_mm: tuple[float, float, float]
    lateral_bleed_mm: float = 0.0
    mean_free_path_mm: float = 0.05
    color_shell_mm: float = 0.5
    surface: Surface = field(default_factory=Surface)
    palette: Mapping[str, tuple[float, float, float]]
    sources: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip() or not self.name.isprintable():
            raise InputError("name", f"{self.name!r}: one line of printable characters is required (exports and "
                                     "reports write it into their headers)")
        check_choice("technology", self.technology, TECHNOLOGIES)
        for key in ("xy_addressability_mm", "layer_height_mm", "lateral_bleed_mm"):  # 0: no limit, no bleed
            value = check_number(key, getattr(self, key), 0.0, MAX_FEATURE_MM)
            if 0.0 < value < MIN_LENGTH_MM:
                raise InputError(key, f"{value!r} is neither 0 (none) nor in [{MIN_LENGTH_MM:g}, {MAX_FEATURE_MM:g}] mm")
        for key in ("max_height_mm", "mean_free_path_mm", "color_shell_mm"):
            check_number(key, getattr(self, key), MIN_LENGTH_MM, MAX_LENGTH_MM)
        check_array("build_volume_mm", self.build_volume_mm, ndim=1, lo=MIN_LENGTH_MM, hi=MAX_LENGTH_MM, shape={0: 3})
        build_z = float(self.build_volume_mm[2])
        check_number("min_feature_mm", self.min_feature_mm, self.xy_addressability_mm, MAX_FEATURE_MM)  # >= a pixel
        if min(self.build_volume_mm[:2]) < self.min_feature_mm:
            raise InputError("build_volume_mm", f"{self.build_volume_mm[0]:g} x {self.build_volume_mm[1]:g} mm across "
                                                f"is less than min_feature_mm ({self.min_feature_mm:g} mm): no bar fits")
        check_number("base_thickness_mm", self.base_thickness_mm, 0.0, build_z - self.layer_height_mm, lo_open=True)
        if not self.layer_height_mm <= self.max_height_mm <= build_z - self.base_thickness_mm:  # (a number: above)
            raise InputError("max_height_mm", f"{self.max_height_mm:g} mm is outside the valid range "
                                              f"[{self.layer_height_mm:g}, {build_z - self.base_thickness_mm:g}] mm: "
                                              "from one layer to the build volume's height less the base plate "
                                              f"({build_z:g} - {self.base_thickness_mm:g} mm), which the bars stand on")
        layers = self.base_thickness_mm / self.layer_height_mm if self.layer_height_mm > 0 else 0.0
        if abs(layers - round(layers)) > 1e-6 * max(layers, 1.0):  # heights snap to layers from the plate's top
            below, above = (max(math.floor(layers), 1) * self.layer_height_mm, math.ceil(layers) * self.layer_height_mm)
            raise InputError("base_thickness_mm", f"{self.base_thickness_mm:g} mm is {layers:.2f} layers of "
                                                  f"{self.layer_height_mm:g} mm: give a whole number of layers "
                                                  f"(such as {below:.6g} or {above:.6g} mm), so that the bars' tops, "
                                                  "snapped to layers from the plate's top, are the printer's layers")
        if not isinstance(self.palette, Mapping) or not self.palette:
            raise InputError("palette", "a table of at least one named linear-RGB colour is required")
        for name, rgb in self.palette.items():
            if not name.strip() or not name.isprintable():
                raise InputError("palette", f"{name!r}: a colour needs a name of one line of printable characters "
                                            "(materials and reports use it)")
            check_array(f"palette.{name}", rgb, ndim=1, lo=0.0, hi=1.0, shape={0: 3})
        object.__setattr__(self, "palette", MappingProxyType({k: tuple(map(float, v)) for k, v in self.palette.items()}))
        if not isinstance(self.sources, Mapping) or not all(isinstance(v, str) for v in self.sources.values()):
            raise InputError("sources", "a table of strings (where each value comes from) is required")
        for key in self.sources:
            if key not in SOURCE_KEYS:
                raise InputError(f"sources.{key}", f"names nothing in the profile; valid: {', '.join(SOURCE_KEYS)}")
        object.__setattr__(self, "sources", MappingProxyType(dict(self.sources)))

    @property
    def base_color(self) -> np.ndarray:
        """The colour (3,) linear RGB of the base plate and of colour-free interiors: the palette's
        ``white``, else white."""
        return np.asarray(self.palette.get("white", (1.0, 1.0, 1.0)))

    @property
    def primaries(self) -> np.ndarray:
        """The palette as an array (k, 3), linear RGB, in the file's order."""
        return np.asarray(list(self.palette.values()))


# what a profile's [sources] may give the source of: its numbers, the surface's by their own names,
# the palette, or "all" of them at once
SOURCE_KEYS = tuple(f.name for f in fields(Printer) if f.name not in ("name", "technology", "surface", "sources")) + \
    tuple(f.name for f in fields(Surface)) + ("all",)


def _shipped() -> dict[str, Path]:
    return {p.stem: Path(str(p)) for p in files("vdinv").joinpath("printers").iterdir() if p.name.endswith(".toml")}


DEFAULT_PRINTER = "polyjet-j850"  # the profile of a command given none (and of a scene without design.printer)


def shipped_printers() -> list[str]:
    """Names of the printer profiles shipped with vdinv."""
    return sorted(_shipped())


def load_printer(name_or_path: str) -> Printer:
    """A shipped profile by name, or a user's profile by path."""
    shipped = _shipped()
    if not name_or_path:
        raise InputError("--printer", f"empty; shipped: {', '.join(sorted(shipped))} (or give the path of a profile .toml)")
    if name_or_path in shipped:
        return _load(shipped[name_or_path])
    if Path(name_or_path).suffix == ".toml" or Path(name_or_path).exists():
        printer = _load(name_or_path)
        if printer.name in shipped and printer != _load(shipped[printer.name]):
            raise InputError("name", f"{printer.name!r} is a shipped profile's name, and this profile differs from "
                                     "it: give it a name of its own (runs and reports record it)"
                             ).within(f"printer profile {name_or_path}:")
        return printer
    raise InputError("--printer", f"unknown printer {name_or_path!r}; shipped: {', '.join(sorted(shipped))} "
                                  "(or give the path of a profile .toml)")


def _load(path: str | Path) -> Printer:
    """The profile in ``path``; an error in it names the file (its keys are not the scene's)."""
    try:
        return load_toml(Printer, path)
    except InputError as err:
        if err.field == str(path):
            raise
        raise err.within(f"printer profile {path}:") from None
