"""User objects: NaN vertices refused, wrong sizes answered with an --object-scale hint."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sim.categories import load_user_object


def _nan_obj(path):
    path.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 nan\nv 0.1 0.1 0.1\n"
                    "f 1 2 3\nf 1 2 4\nf 2 3 5\nf 1 3 5\nf 1 4 5\n")
    return path


def test_nan_vertex_is_refused_not_repaired(tmp_path):
    with pytest.raises(ValueError, match=r"1 vertices with NaN or infinite coordinates") as err:
        load_user_object("mug", _nan_obj(tmp_path / "nan.obj"), tmp_path / "cache")
    assert "\n" not in str(err.value)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # numpy, on the NaN transform
def test_nan_in_a_urdf_primitive_is_refused(tmp_path):
    (tmp_path / "nan.urdf").write_text(
        "<robot name='x'><link name='a'><visual><origin xyz='0 nan 0'/><geometry><box size='0.1 0.1 0.1'/>"
        "</geometry></visual></link></robot>")
    with pytest.raises(ValueError, match="NaN or infinite"):
        load_user_object("box", tmp_path / "nan.urdf", tmp_path / "cache")


@pytest.mark.parametrize("size, scale, hint", [
    (150.0, 1.0, r"looks like millimetres: try --object-scale 0\.001"),  # a 15 cm mug exported in mm
    (15.0, 1.0, r"looks like centimetres( or \w+)?: try --object-scale 0\.01"),
    (0.002, 1.0, r"try --object-scale \d+"),  # 2 mm: no common unit fits
    (0.15, 1000.0, r"looks like metres: try --object-scale 1 "),  # the scale given the wrong way round
])
def test_wrong_size_gets_an_object_scale_hint(tmp_path, size, scale, hint):
    path = tmp_path / "mug.stl"
    trimesh.creation.cylinder(radius=size * 0.3, height=size).export(path)
    with pytest.raises(ValueError, match=hint) as err:
        load_user_object("mug", path, tmp_path / "cache", scale=scale)
    assert "camera" not in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("instance.json"))


def test_plausible_size_passes(tmp_path):
    path = tmp_path / "mug.stl"
    trimesh.creation.cylinder(radius=0.045, height=0.15).export(path)
    inst = load_user_object("mug", path, tmp_path / "cache")
    np.testing.assert_allclose(inst.extents, (0.09, 0.09, 0.15), atol=2e-3)
