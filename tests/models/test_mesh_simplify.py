"""Simplified COLLADA copies keep their geometry's extent with far fewer triangles, and Baxter
loads with them."""

import re

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models import baxter, example_robot_data_dir
from robust_dexterity.models.mesh_simplify import simplify_dae

E0 = "robots/baxter_description/meshes/upper_elbow/E0.DAE"


def _positions_and_triangles(text):
    arrays = re.findall(r'<float_array id="([^"]*)"[^>]*>([^<]*)<', text)
    points = np.concatenate(
        [np.array(v.split(), float) for k, v in arrays if k.lower().endswith("positions-array")]
    ).reshape(-1, 3)
    triangles = sum(int(c) for c in re.findall(r'<triangles[^>]*count="(\d+)"', text))
    triangles += sum(int(c) for c in re.findall(r'<polylist[^>]*count="(\d+)"', text))
    return points, triangles


def test_simplified_mesh_keeps_its_extent_with_fewer_triangles():
    original = (example_robot_data_dir() / E0).read_text()
    simplified = simplify_dae(original, 0.025)
    p0, t0 = _positions_and_triangles(original)
    p1, t1 = _positions_and_triangles(simplified)
    assert t1 < 0.3 * t0, (t0, t1)
    diagonal = np.linalg.norm(p0.max(axis=0) - p0.min(axis=0))
    # Cluster means stay inside the original box (up to the 5 digits written) and within one cell
    # of its faces.
    rounding = 1e-4 * diagonal
    assert np.all(p1.min(axis=0) >= p0.min(axis=0) - rounding)
    assert np.all(p1.max(axis=0) <= p0.max(axis=0) + rounding)
    assert np.abs(p1.max(axis=0) - p0.max(axis=0)).max() <= 0.025 * diagonal
    assert len(simplified) < 0.5 * len(original)


def test_baxter_loads_with_simplified_visuals():
    plant = MultibodyPlant(0.0)
    handles = baxter.add_baxter(plant, simplified_visuals=True)
    assert len(handles.arm_joints) == baxter.NUM_ARM_JOINTS
    text, _ = baxter.cleaned_baxter_urdf(False, simplified_visuals=True)
    assert ".DAE" not in text and text.count(".dae") == text.count("<mesh")


def test_bad_cell_fraction_is_an_error():
    with pytest.raises(ValueError, match="cell_fraction"):
        simplify_dae("<COLLADA/>", 1.5)
