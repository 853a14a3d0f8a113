"""A user mug's handle region, derived from its mesh."""
import numpy as np
import pybullet_data
import pytest

from sim.categories import features as F
from sim.categories import load_user_object
from sim.categories.handle import handle_box
from sim.categories.rigid import mug

MUG_URDF = f"{pybullet_data.getDataPath()}/objects/mug.urdf"


@pytest.mark.parametrize("instance_id", [5, 1_000_001, 1_000_007])
def test_derived_box_matches_the_procedural_mugs_own(instance_id):
    model = mug(instance_id)
    vertices = np.concatenate([p.visual_mesh().vertices for p in model.parts])
    lo, hi = handle_box(vertices)
    np.testing.assert_allclose(lo, model.features[F.HANDLE_BOX_MIN].points[0], atol=1.5e-3)
    np.testing.assert_allclose(hi, model.features[F.HANDLE_BOX_MAX].points[0], atol=1.5e-3)


def test_a_cup_without_handle_has_no_box():
    rng = np.random.default_rng(0)
    angle, z = rng.uniform(-np.pi, np.pi, 500), rng.uniform(0, 0.1, 500)
    cup = np.stack([0.04 * np.cos(angle), 0.04 * np.sin(angle), z], axis=1)
    assert handle_box(cup) is None


def test_pybullet_mug_gets_a_handle_box_and_a_wrong_frame_gets_a_hint(tmp_path):
    inst = load_user_object("mug", MUG_URDF, tmp_path, object_frame=(0, 0, 0, 0, 0, np.pi / 2))
    lo, hi = np.asarray(inst.features[F.HANDLE_BOX_MIN][0]), np.asarray(inst.features[F.HANDLE_BOX_MAX][0])
    assert lo[0] > 0.02 and hi[1] - lo[1] < 0.02  # on +x, thin across
    with pytest.raises(ValueError, match=r"points along \+y.*\+1.5708 rad"):
        load_user_object("mug", MUG_URDF, tmp_path)
