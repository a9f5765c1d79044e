"""The compiled Xi sampler (synthesis/hand_dynamics_kernel.py) against its numpy reference: the
proposals' joint-box masks the same on whole chunks (the joint angles to an ulp: the kernel calls
libm's acos and atan, numpy may round them differently), the implemented-law models to rounding,
the same errors."""

import math

import numpy as np
import pytest
from robust_dexterity.models.hand import XO_EQ, XO_IC2, HandGeometry
from robust_dexterity.synthesis import hand_dynamics, hand_dynamics_kernel
from robust_dexterity.synthesis.grasp import DELTA_RANGE
from robust_dexterity.synthesis.scenarios import (
    CHUNK,
    LOOP_SQUEEZE_RANGE,
    Q_BOX,
    _propose,
    in_joint_box,
    sample_scenarios,
)

GEOMETRY = hand_dynamics.DEFAULT_GEOMETRY
# Another hand: every packed constant differs from the default's.
OTHER = HandGeometry.solved(
    fingertip_radius=0.004, mount_tilt=math.radians(12.0), link_mass_per_length=3.0, object_mass=0.5
)
GEOMETRIES = pytest.mark.parametrize("geometry", [GEOMETRY, OTHER], ids=["default", "other"])
TOLERANCE = 1e-12


def _reference_mask(x_o, delta, q_box=Q_BOX, geometry=GEOMETRY):
    with np.errstate(invalid="ignore"):
        q = hand_dynamics.inverse_kinematics(x_o, delta, geometry, check=False)
    keep = np.all((q >= q_box[0]) & (q <= q_box[1]), axis=-1) & ~np.isnan(q).any(axis=-1)
    if q_box is Q_BOX:
        np.testing.assert_array_equal(keep, in_joint_box(q))
    return keep, q


def _relative_error(value, reference):
    """Largest per-scenario ||value - reference|| / ||reference|| (Frobenius)."""
    n = len(reference)
    diff = np.linalg.norm((value - reference).reshape(n, -1), axis=1)
    return float((diff / np.linalg.norm(reference.reshape(n, -1), axis=1)).max())


def _u_error(u, reference, normal_force):
    """u* balances the squeeze's moment at the offset contact: near delta = 0 it is a small
    difference of forces of the squeeze's size (it vanishes at the design points, where only its
    rounding is left, and that depends on the CPU's libm), so that is its scale."""
    scale = np.linalg.norm(reference, axis=1) + np.broadcast_to(normal_force, len(reference))
    return float((np.linalg.norm(u - reference, axis=1) / scale).max())


def _v_error(v, reference_a, reference_b, reference_v, x_o, normal_force):
    """V = f(x*) + A (x_eq - x_hat*) is, at small delta, a small difference of larger terms: its
    rounding is A's times the offset from x_eq, plus f's, the squeeze's forces through B (f
    vanishes at the design points, where only its rounding is left), so that is its scale."""
    n = len(x_o)
    scale = (
        np.linalg.norm(reference_v, axis=1)
        + np.linalg.norm(reference_a.reshape(n, -1), axis=1) * np.linalg.norm(XO_EQ - x_o, axis=1)
        + np.linalg.norm(reference_b.reshape(n, -1), axis=1) * np.broadcast_to(normal_force, n)
    )
    return float((np.linalg.norm(v - reference_v, axis=1) / scale).max())


@GEOMETRIES
def test_proposal_masks_are_the_references_bit_for_bit(geometry):
    """Whole chunks of the sampler's proposals (a few per chunk cannot be grasped: NaN angles),
    and a chunk from a wider box, most of whose poses are unreachable."""
    unreachable = 0
    for seed, chunk in [(0, 0), (0, 1), (7, 3), (12345, 40), (3, 999)]:
        x_o, delta, _, keep = _propose(seed, chunk, geometry, LOOP_SQUEEZE_RANGE)
        reference, q = _reference_mask(x_o, delta, geometry=geometry)
        np.testing.assert_array_equal(keep, reference)
        unreachable += int(np.isnan(q).any(axis=-1).sum())
    assert unreachable > 10
    rng = np.random.default_rng(5)
    x_o = rng.uniform([-0.15, -0.05, -3.0], [0.1, 0.2, 3.0], size=(CHUNK, 3))
    delta = rng.uniform(*DELTA_RANGE, size=CHUNK)
    reference, q = _reference_mask(x_o, delta, geometry=geometry)
    assert np.isnan(q).any(axis=-1).mean() > 0.5 and reference.any()
    mine = hand_dynamics_kernel.proposals_in_joint_box(x_o, delta, Q_BOX, geometry)
    np.testing.assert_array_equal(mine, reference)


def test_joint_angles_on_the_box_edges_decide_as_the_reference_to_an_ulp():
    """A box spanned by the joint angles of a chunk's accepted proposals: each of its bounds is
    one of them, accepted on the edge. The kernel repeats inverse_kinematics' operations in the
    same order, with libm's acos and atan; numpy's own may round differently in the last place
    (numpy 2's AVX-512 loops do, on the CPUs that have them), so on such an edge a proposal may go
    either way, and only there: the angles agree to a few ulps of pi."""
    x_o, delta, _, keep = _propose(2, 0, GEOMETRY, LOOP_SQUEEZE_RANGE)
    q = hand_dynamics.inverse_kinematics(x_o[keep], delta[keep], GEOMETRY)
    box = (q.min(axis=0), q.max(axis=0))
    reference, _ = _reference_mask(x_o, delta, box)
    np.testing.assert_array_equal(reference, keep)

    def kernel(tolerance):  # the kernel's mask on the box widened by tolerance (rad)
        wider = (box[0] - tolerance, box[1] + tolerance)
        return hand_dynamics_kernel.proposals_in_joint_box(x_o, delta, wider, GEOMETRY)

    ulps = 4 * np.spacing(np.pi)
    assert (kernel(0.0) != reference).sum() <= q.shape[1] * 2  # at most the box's spanning points
    assert kernel(ulps)[reference].all()  # every proposal numpy accepts, within 4 ulps of pi
    assert reference[kernel(-ulps)].all()  # and none that numpy rejects


def _operating_points(geometry):
    """Accepted proposals of a few chunks (about 2700) and the design points: IC1 and IC2 at
    delta = 0 and at both ends of Delta."""
    x_o = [np.tile(XO_EQ, (3, 1)), np.tile(XO_IC2, (3, 1))]
    delta = [np.array([0.0, *DELTA_RANGE] * 2)]
    normal_force = [np.full(6, 0.2)]
    for seed, chunk in [(1, 0), (9, 5), (4, 2)]:
        proposals, offsets, squeezes, keep = _propose(seed, chunk, geometry, LOOP_SQUEEZE_RANGE)
        x_o.append(proposals[keep])
        delta.append(offsets[keep])
        normal_force.append(squeezes[keep])
    return np.concatenate(x_o), np.concatenate(delta), np.concatenate(normal_force)


@GEOMETRIES
def test_linearization_is_the_references(geometry):
    x_o, delta, normal_force = _operating_points(geometry)
    assert len(x_o) > 2000
    args = (x_o, delta, normal_force, geometry)
    a, b, v, u_star = hand_dynamics_kernel.linearize_implemented(*args)
    ref_a, ref_b, ref_v, ref_u = hand_dynamics.linearize_implemented(*args)
    assert _relative_error(a, ref_a) <= TOLERANCE
    assert _relative_error(b, ref_b) <= TOLERANCE
    assert _u_error(u_star, ref_u, normal_force) <= TOLERANCE
    assert _v_error(v, ref_a, ref_b, ref_v, x_o, normal_force) <= TOLERANCE
    # The structure is exact: [[0, *], [*, 0]] and [[0], [*]], V's position rows zero.
    for block in (a[:, :3, :3], a[:, 3:, 3:], b[:, :3], v[:, :3]):
        np.testing.assert_array_equal(block, 0.0)
    # A single point and scalar delta / squeeze, as the reference takes them.
    one = hand_dynamics_kernel.linearize_implemented(XO_IC2, 0.004, 0.3)
    for mine, reference in zip(
        one, hand_dynamics.linearize_implemented(XO_IC2, 0.004, 0.3), strict=True
    ):
        assert mine.shape == reference.shape
        np.testing.assert_allclose(mine, reference, rtol=1e-10, atol=1e-12)


def _same_error(*args, geometry=GEOMETRY):
    with pytest.raises(ValueError) as reference:
        hand_dynamics.linearize_implemented(*args, geometry)
    with pytest.raises(ValueError) as mine:
        hand_dynamics_kernel.linearize_implemented(*args, geometry)
    assert str(mine.value) == str(reference.value)
    return str(mine.value)


def test_squeeze_outside_the_cone_is_the_references_error():
    # Below the loop's minimum normal force at one point of a batch (the message names its force).
    x_o = np.array([XO_EQ, XO_IC2, XO_EQ + np.array([0.005, -0.01, 0.2])])
    message = _same_error(x_o, np.array([0.001, 0.004, -0.003]), np.array([0.2, 0.04, 0.2]))
    assert "friction cone" in message and "contact" in message


@pytest.mark.parametrize(
    ("x_o", "delta", "normal_force", "geometry", "match"),
    [
        (XO_EQ, 0.0, 0.2, HandGeometry(gravity_in_plane=9.81), "gravity_in_plane"),
        (XO_EQ + np.array([np.nan, 0, 0]), 0.0, 0.2, GEOMETRY, "NaN"),
        (XO_EQ, 0.006, 0.2, GEOMETRY, "outside Delta"),
        (XO_EQ, 0.0, 0.0, GEOMETRY, "must be positive"),
        (XO_EQ + np.array([0.3, 0, 0]), 0.0, 0.2, GEOMETRY, "no grasp"),
        (XO_EQ[:2], 0.0, 0.2, GEOMETRY, "last dimension 3"),
    ],
)
def test_bad_input_is_the_references_error(x_o, delta, normal_force, geometry, match):
    assert match in _same_error(np.asarray(x_o), delta, normal_force, geometry=geometry)


def test_the_sampler_gives_the_numpy_models():
    """sample_scenarios("xi") (the kernels) against the reference linearization of the batch's
    own operating points; the torques are the law's at the kernel's u*."""
    batch = sample_scenarios("xi", 3000, seed=11)
    a, b, v, u_star = hand_dynamics.linearize_implemented(
        batch.x_o, batch.delta, batch.normal_force
    )
    assert _relative_error(batch.A, a) <= TOLERANCE
    assert _relative_error(batch.B, b) <= TOLERANCE
    assert _v_error(batch.V, a, b, v, batch.x_o, batch.normal_force) <= TOLERANCE
    tau = hand_dynamics.implemented_law_forces(batch.q, u_star, batch.normal_force)[0]
    assert _relative_error(batch.tau, tau) <= TOLERANCE
    np.testing.assert_array_equal(batch.q, hand_dynamics.inverse_kinematics(batch.x_o, batch.delta))
