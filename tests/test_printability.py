"""Printability checks and the printability command."""

import numpy as np
import pytest

from vdinv.cli import main
from vdinv.designs import Design, save
from vdinv.errors import InputError
from vdinv.printability import check, printed_heights, snap_heights
from vdinv.printers import load_printer


def design(n=8, pitch=0.5, top=3.0, rows=None):
    rng = np.random.default_rng(0)
    shape = (rows or n, n)
    return Design(rng.uniform(0, top, shape), rng.uniform(0, 1, shape + (3,)), pitch)


def test_snapping_to_layers():
    np.testing.assert_allclose(snap_heights(np.array([0.0, 0.013, 0.021, 1.0]), 0.014), [0.0, 0.014, 0.028, 0.994])
    h = np.array([0.1234])
    assert snap_heights(h, 0.0) is h


def test_snapped_bars_stay_within_the_printer_height_and_the_volume_counts_them_snapped():
    """10.1 mm bars on 0.3 mm layers round to 10.2 mm, above a 10.1 mm maximum: they print at 9.9."""
    from dataclasses import replace

    from vdinv.exports import printable_mesh

    printer = replace(load_printer("polyjet-j850"), layer_height_mm=0.3, max_height_mm=10.1,
                      build_volume_mm=(490.0, 390.0, 11.1), base_thickness_mm=0.9)
    tall = Design(np.full((4, 4), 10.1), np.full((4, 4, 3), 0.5), 0.5)
    assert not any(f.fatal for f in check(tall, printer))
    mesh = printable_mesh(tall, printer)
    assert np.ptp(mesh.vertices[:, 2]) == pytest.approx(9.9 + 0.9)
    np.testing.assert_allclose(snap_heights(np.array([10.1, 10.2, 9.0]), 0.3, 10.1), [9.9, 10.2, 9.0])
    with pytest.raises(InputError, match=r"max_height_mm: 10.1 mm is outside the valid range \[0.3, 9.6\] mm"):
        replace(printer, build_volume_mm=(490.0, 390.0, 10.5))  # 10.1 mm of bars on the 0.9 mm plate: too tall
    barely = replace(printer, build_volume_mm=(1.996, 390.0, 11.1))  # 4 microns short: the message shows them
    assert check(tall, barely)[0].message == "2.000 x 2.000 x 10.800 mm in 1.996 x 390 x 11.1 mm: does not fit"
    # a lower limit of the caller's (fine-tuning keeps the scene's) holds too: 2 mm bars round to 2.1, print at 1.8
    np.testing.assert_allclose(printed_heights(np.array([2.0, 1.0]), printer, max_mm=2.0), [1.8, 0.9])


def test_a_fitting_design_is_printable_and_the_findings_are_complete():
    findings = check(design(), load_printer("polyjet-j850"))
    assert [f.check for f in findings] == ["build volume", "height", "feature size", "addressability", "layers",
                                           "gamut"]
    assert not any(f.fatal for f in findings)
    quick = check(design(), load_printer("polyjet-j850"), gamut=False)  # what the export asks: no gamut search
    assert [f.check for f in quick] == [f.check for f in findings][:-1]


@pytest.mark.parametrize("d, printer, failing", [
    (design(n=1200, rows=1), "fdm-4color", ["build volume"]),
    (design(pitch=0.2), "fdm-4color", ["feature size"]),
    (design(top=300.0), "polyjet-j850", ["build volume", "height"]),
])
def test_unprintable_designs(d, printer, failing):
    assert [f.check for f in check(d, load_printer(printer)) if f.fatal] == failing


def test_printability_command_exit_codes(tmp_path, capsys):
    good, bad = tmp_path / "good.npz", tmp_path / "bad.npz"
    save(design(), good)
    save(design(pitch=0.2), bad)
    assert main(["printability", str(good), "--printer", "polyjet-j850"]) == 0
    assert "printable on polyjet-j850" in capsys.readouterr().out
    assert main(["printability", str(bad), "--printer", "fdm-4color"]) == 1
    assert "PROBLEM  feature size" in capsys.readouterr().out
    # printable, but visibly off the design: 0.5 mm bars on a 0.4 mm extrusion grid, colours out of gamut
    assert main(["printability", str(good), "--printer", "fdm-4color"]) == 0
    out = capsys.readouterr().out
    assert "   warn  addressability  a bar is 1.25 printer pixels wide; edges move by up to 0.2000 mm, 40% of a bar" in out
    assert "   warn  gamut" in out and "printable on fdm-4color" in out
    assert "     ok  gamut" in main_output(good, "polyjet-j850", capsys)  # inside the nominal PolyJet gamut
    assert main(["printability", str(good), "--printer", "nope"]) == 2
    assert "unknown printer 'nope'" in capsys.readouterr().err


def main_output(path, printer, capsys):
    assert main(["printability", str(path), "--printer", printer]) == 0
    return capsys.readouterr().out
