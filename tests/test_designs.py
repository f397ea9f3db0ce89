"""Design files: round trip and validation."""

import io
import zipfile

import numpy as np
import pytest

from vdinv.designs import Design, load, save
from vdinv.errors import InputError


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    d = Design(rng.uniform(0, 4, (3, 5)), rng.uniform(0, 1, (3, 5, 3)), 0.5, rng.uniform(0, 1, (3, 5, 5, 3)))
    back = load(save(d, tmp_path / "design.npz"))
    np.testing.assert_array_equal(back.heights, d.heights)
    np.testing.assert_array_equal(back.face_colors, d.face_colors)
    assert back.pitch_mm == 0.5 and back.render_colors.shape == (3, 5, 5, 3)
    assert list(tmp_path.iterdir()) == [tmp_path / "design.npz"]


@pytest.mark.parametrize("arrays, message", [
    (dict(heights=np.full((2, 2), np.nan), colors=np.zeros((2, 2, 3)), pitch_mm=0.5), "heights: contains NaN"),
    (dict(heights=-np.ones((2, 2)), colors=np.zeros((2, 2, 3)), pitch_mm=0.5), "heights: values must lie in"),
    (dict(heights=np.ones((2, 2)), colors=np.zeros((2, 3, 3)), pitch_mm=0.5), "colors: axis 1 must have length 2"),
    (dict(heights=np.ones((2, 2)), colors=np.full((2, 2, 3), 1.5), pitch_mm=0.5), r"colors: values must lie in \[0, 1\]"),
    (dict(heights=np.ones((2, 2)), colors=np.zeros((2, 2, 3)), pitch_mm=0.0), "pitch_mm: 0.0 is outside"),
    (dict(heights=np.full((2, 2), 1e300), colors=np.zeros((2, 2, 3)), pitch_mm=0.5),
     r"heights: values must lie in \[0, 10000\], got \[1e\+300, 1e\+300\]"),
    (dict(heights=np.ones((2, 2)), colors=np.zeros((2, 2, 3)), pitch_mm=1e308),
     r"pitch_mm: 1e\+308 is outside the valid range \(0, 100\]"),
    (dict(heights=np.ones((2, 2)), colors=np.zeros((2, 2, 3))), "pitch_mm: missing"),
    (dict(heights=np.ones((2, 2)), colors=np.zeros((2, 2, 3)), pitch_mm=0.5, colours=1), "colours: unknown key"),
    (dict(heights=np.ones((2, 2)), colors=np.zeros((2, 2, 3)), pitch_mm=0.5, face_colors=np.zeros((2, 2, 4, 3))),
     "face_colors: axis 2 must have length 5"),
])
def test_bad_files_name_the_key(tmp_path, arrays, message):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(InputError, match=message):
        load(path)


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(InputError, match="design file not found"):
        load(tmp_path / "nope.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not an .npz design file"):
        load(tmp_path / "junk.npz")
    with zipfile.ZipFile(tmp_path / "cut.npz", "w") as z:  # a zip, but its member is cut short
        z.writestr("heights.npy", b"\x93NUMPY\x01\x00")
    with pytest.raises(InputError, match="not a readable .npz design file"):
        load(tmp_path / "cut.npz")
    # a header that claims 10^10 values over 64 bytes: refused before numpy allocates 75 GB
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, {"descr": "<f8", "fortran_order": False, "shape": (100000, 100000)})
    with zipfile.ZipFile(tmp_path / "huge.npz", "w") as z:
        z.writestr("heights.npy", member.getvalue() + bytes(64))
    with pytest.raises(InputError, match=r"not a readable .npz design file \(ValueError: member heights.npy claims "
                                         r"\(100000, 100000\) of float64 \(80000000000 bytes\) and holds 64 bytes"):
        load(tmp_path / "huge.npz")
    # Python objects (a pickle) and a member that is no array at all: each said as what it is
    good = {"heights": np.ones((2, 2)), "colors": np.zeros((2, 2, 3)), "pitch_mm": np.float64(0.5)}
    np.savez(tmp_path / "objects.npz", **{**good, "heights": np.array([np.ones((2, 2))] * 2, dtype=object)})
    with pytest.raises(InputError, match=r"member heights.npy holds Python objects \(object\), which are read only "
                                         r"by unpickling: save numbers"):
        load(tmp_path / "objects.npz")
    np.savez(tmp_path / "readme.npz", **good)
    with zipfile.ZipFile(tmp_path / "readme.npz", "a") as z:
        z.writestr("readme.txt", b"made by hand")
    with pytest.raises(InputError, match=r"readme.npz: readme.txt: unknown key; valid keys: "):
        load(tmp_path / "readme.npz")


def test_a_design_saved_under_any_name_is_that_file_alone(tmp_path):
    """numpy adds ``.npz`` to a name without it: the design still goes to the name given."""
    d = Design(np.full((2, 3), 0.5), np.full((2, 3, 3), 0.25), 0.5)
    save(d, tmp_path / "b")
    assert [p.name for p in tmp_path.iterdir()] == ["b"]
    np.testing.assert_array_equal(load(tmp_path / "b").heights, d.heights)
