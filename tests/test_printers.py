"""Printer profiles: the shipped ones, their sources, the listing, and bad profiles."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from vdinv import printability
from vdinv.cli import main
from vdinv.designs import MAX_HEIGHT_MM, Design
from vdinv.errors import InputError
from vdinv.printers import Printer, load_printer, shipped_printers

NUMBERS = [f.name for f in dataclasses.fields(Printer) if f.name not in ("name", "technology", "palette", "sources",
                                                                         "surface")]


def test_the_required_profiles_are_shipped():
    assert {"ideal", "polyjet-j850", "fdm-4color"} <= set(shipped_printers())


@pytest.mark.parametrize("name", shipped_printers())
def test_every_shipped_number_has_a_source(name):
    printer = load_printer(name)
    assert printer.name == name and printer.primaries.shape[1] == 3
    if name != "ideal":
        missing = [k for k in NUMBERS + ["roughness", "ior", "palette"] if k not in printer.sources]
        assert not missing, missing
    else:
        assert "all" in printer.sources


def test_printers_lists_one_name_per_line(capsys):
    assert main(["printers"]) == 0
    assert capsys.readouterr().out.split("\n")[:-1] == shipped_printers()


def test_printers_details_is_a_table_of_every_loaded_profile(capsys):
    assert main(["printers", "--details"]) == 0
    rows = [line.strip("|").split(" | ") for line in capsys.readouterr().out.splitlines()[2:]]
    assert [r[0].strip() for r in rows] == shipped_printers()
    for row in rows:
        p = load_printer(row[0].strip())
        assert [float(v) for v in row[2:10]] == pytest.approx(
            [p.xy_addressability_mm, p.layer_height_mm, p.min_feature_mm, p.max_height_mm, p.base_thickness_mm,
             p.lateral_bleed_mm, p.surface.roughness, p.surface.ior], rel=1e-5)
        assert row[1] == p.technology and row[10].strip() == ", ".join(p.palette)


def test_unknown_printer_and_bad_profiles(tmp_path):
    with pytest.raises(InputError, match="--printer: unknown printer 'j950'; shipped: (.*, )?fdm-4color, (.*, )?ideal"):
        load_printer("j950")
    path = tmp_path / "mine.toml"
    text = (load_printer.__globals__["_shipped"]()["fdm-4color"]).read_text()
    path.write_text(text.replace("layer_height_mm = 0.2", "layer_height_mm = -0.2"))
    with pytest.raises(InputError, match=r"layer_height_mm: -0.2 is outside the valid range \[0, 10\]"):
        load_printer(str(path))
    path.write_text(text.replace("[palette]", "[palette]\ngold = [1.2, 0.8, 0.1]"))
    with pytest.raises(InputError, match=r"palette.gold: values must lie in \[0, 1\]"):
        load_printer(str(path))
    path.write_text(text.replace('technology = "fdm"', 'technology = "fdm"\nnozzle = 0.4'))
    with pytest.raises(InputError, match="nozzle: unknown key"):
        load_printer(str(path))
    path.write_text(text.replace("[sources]", "[sources]\nlayer_hieght_mm = \"a misspelt key\""))
    with pytest.raises(InputError, match=r"^printer profile .*mine.toml: sources.layer_hieght_mm: names nothing in the "
                                         r"profile; valid: xy_addressability_mm, layer_height_mm, "):
        load_printer(str(path))
    path.write_text(text.replace("lateral_bleed_mm = 0.0", "lateral_bleed_mm = 0.1"))  # still named fdm-4color
    with pytest.raises(InputError, match=r"^printer profile .*mine.toml: name: 'fdm-4color' is a shipped profile's "
                                         r"name, and this profile differs from it: give it a name of its own"):
        load_printer(str(path))
    path.write_text(text)  # the shipped profile under another path is the shipped profile
    assert load_printer(str(path)) == load_printer("fdm-4color")


@pytest.mark.parametrize("name", shipped_printers())
def test_a_bar_of_the_profiles_maximum_height_fits_the_build_volume_on_its_plate(name):
    """The bars stand on the base plate, so a profile's height limit leaves the plate its room: a
    design of the tallest bars passes both the height and the build-volume checks, and a profile
    whose limit is the whole build height is refused, naming the key and the range."""
    printer = load_printer(name)
    tallest = min(printer.max_height_mm, MAX_HEIGHT_MM)  # (the ideal printer's limit is beyond any design's)
    design = Design(np.full((2, 2), tallest), np.full((2, 2, 3), 0.5), max(printer.min_feature_mm, 1.0))
    findings = {f.check: f for f in printability.check(design, printer, gamut=False)}
    assert not findings["height"].fatal and not findings["build volume"].fatal, findings
    with pytest.raises(InputError, match=r"^max_height_mm: .* is outside the valid range \[.*\] mm: from one layer "
                                         r"to the build volume's height less the base plate"):
        dataclasses.replace(printer, max_height_mm=float(printer.build_volume_mm[2]))


def test_an_error_in_a_shipped_profile_names_its_file(tmp_path, monkeypatch):
    broken = tmp_path / "broken.toml"
    broken.write_text((load_printer.__globals__["_shipped"]()["ideal"]).read_text().replace(
        'name = "ideal"', 'name = "broken"').replace('technology = "ideal"', 'technology = "binder-jetting"'))
    monkeypatch.setitem(load_printer.__globals__, "_shipped", lambda: {"broken": broken})
    with pytest.raises(InputError, match=r"^printer profile .*broken.toml: technology: unknown value 'binder-jetting'"):
        load_printer("broken")


def test_python_dash_m_vdinv_is_the_command():
    out = subprocess.run([sys.executable, "-m", "vdinv", "printers"], check=True, capture_output=True, text=True)
    assert out.stdout.split("\n")[:-1] == shipped_printers()
