"""The hand model: geometry solve, model files, forward kinematics at IC1/IC2, the grasp map."""

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder
from robust_dexterity.models import MODELS_DIR
from robust_dexterity.models.hand import (
    Q_EQ,
    Q_IC2,
    XO_EQ,
    XO_IC2,
    ContactMaterial,
    HandGeometry,
    add_hand_and_object,
    load_hand_geometry,
    model_texts,
    set_hand_state,
    solve_finger_geometry,
)
from robust_dexterity.synthesis.grasp import DELTA_RANGE, grasp_map, grasp_null_space, grasp_pinv


def _plant(geometry=None):
    geometry = HandGeometry() if geometry is None else geometry
    plant = MultibodyPlant(0.0)
    handles = add_hand_and_object(plant, geometry)
    plant.Finalize()
    return plant, handles


def test_untilted_point_fingertip_solution_matches_the_earlier_issue():
    # Without a mounting tilt (tau = 0) and with point fingertips, finger 1 measured mirrored: the
    # earlier issue's numbers (mm). That hand and its finger-2-mirrored twin cross below the object.
    (b1x, b1y, l11, l12), (b2x, b2y, l21, l22) = solve_finger_geometry(
        0.0, mirrored=(True, False), mount_tilt=0.0
    )
    np.testing.assert_allclose(
        np.array([b1x, b1y, l11, l12]) * 1e3, [33.0, -62.6, 98.0, 57.1], atol=0.06
    )
    np.testing.assert_allclose(
        np.array([b2x, b2y, l21, l22]) * 1e3, [-79.6, -64.0, 107.3, 49.1], atol=0.06
    )
    (c1x, c1y, m11, m12), (c2x, c2y, m21, m22) = solve_finger_geometry(0.0, mount_tilt=0.0)
    np.testing.assert_allclose([m11, m12, m21, m22], [l11, l12, l21, l22], rtol=1e-12)
    np.testing.assert_allclose([c1x, c1y, c2x, c2y], [-b1x, b1y, -0.070 - b2x, b2y], atol=1e-12)
    assert c1x < c2x  # finger 1 (right contact) has its base left of finger 2's: crossed


def test_tilted_solution_matches_the_issue_at_9_degrees():
    # Issue 12's numbers (mm) for tau = 9 deg, 5 mm fingertips, finger 2 mirrored.
    (b1x, b1y, l11, l12), (b2x, b2y, l21, l22) = solve_finger_geometry(
        0.005, mount_tilt=np.radians(9.0)
    )
    np.testing.assert_allclose(
        np.array([b1x, b1y, l11, l12]) * 1e3, [3.412, -60.967, 84.785, 65.024], atol=6e-4
    )
    np.testing.assert_allclose(
        np.array([b2x, b2y, l21, l22]) * 1e3, [-26.537, -62.635, 93.324, 55.727], atol=6e-4
    )
    g = HandGeometry()
    assert g.mount_tilt == pytest.approx(np.radians(9.0))
    assert g.finger1_base[0] > g.finger2_base[0]  # V-shaped: finger 1 on the right


def test_elbows_stay_outside_the_object_and_bases_below_it():
    """Each distal link reaches its face from outside: at IC1 and IC2 the middle joint of finger 1
    is to the right of the +x face and that of finger 2 to the left of the -x face; both bases sit
    below the object's lowest edge."""
    g = HandGeometry()
    for q, x_o in ((Q_EQ, XO_EQ), (Q_IC2, XO_IC2)):
        points = g.finger_points(q)
        assert points[0, 1, 0] > x_o[0] + g.r0 + g.fingertip_radius
        assert points[1, 1, 0] < x_o[0] - g.r0 - g.fingertip_radius
        assert points[:, 0, 1].max() < x_o[1] - g.object_height / 2
        np.testing.assert_allclose(
            points[:, 2],
            [
                x_o[:2] + np.array([g.r0 + g.fingertip_radius, 0]),
                x_o[:2] - np.array([g.r0 + 0.005, 0]),
            ],
            atol=1e-9,
        )


@pytest.mark.parametrize("tilt_deg", [-80.0, 30.0, 60.0])
def test_a_tilt_that_makes_the_grasps_unreachable_is_an_error_naming_it(tilt_deg):
    with pytest.raises(ValueError, match="mount_tilt"):
        HandGeometry.solved(mount_tilt=np.radians(tilt_deg))
    with pytest.raises(ValueError, match="mount_tilt"):
        HandGeometry(mount_tilt=2.0)


def test_defaults_are_the_solved_geometry():
    solved = HandGeometry.solved()
    default = HandGeometry()
    for field in ("finger1_base", "finger1_links", "finger2_base", "finger2_links"):
        np.testing.assert_allclose(getattr(default, field), getattr(solved, field), atol=1e-10)


def test_static_model_files_match_the_generator():
    for rel, text in model_texts().items():
        assert (MODELS_DIR / rel).read_text() == text, f"{rel} is stale: run python -m models.hand"


@pytest.mark.parametrize(("q", "x_o"), [(Q_EQ, XO_EQ), (Q_IC2, XO_IC2)], ids=["IC1", "IC2"])
@pytest.mark.parametrize("radius", [0.005, 0.0, 0.002])
def test_drake_fingertips_touch_the_contacts_of_G0(q, x_o, radius):
    geometry = HandGeometry.solved(radius)
    plant, handles = _plant(geometry)
    context = plant.CreateDefaultContext()
    set_hand_state(plant, context, handles, q, x_o)
    # Contact 1 at +r0 on the object's x axis, contact 2 at -r0; tip centres one radius outside.
    expected = [
        [x_o[0] + geometry.r0 + radius, x_o[1], 0.0],
        [x_o[0] - geometry.r0 - radius, x_o[1], 0.0],
    ]
    for frame, point in zip(handles.fingertip_frames, expected, strict=True):
        np.testing.assert_allclose(frame.CalcPoseInWorld(context).translation(), point, atol=1e-9)
    # And the fingertip spheres touch the object's faces: signed distance ~ 0.
    x_face = [x_o[0] + geometry.r0, x_o[0] - geometry.r0]
    for frame, face in zip(handles.fingertip_frames, x_face, strict=True):
        centre = frame.CalcPoseInWorld(context).translation()
        assert abs(abs(centre[0] - face) - radius) < 1e-9


def test_plant_structure():
    plant, handles = _plant()
    assert plant.num_positions() == 7 and plant.num_actuators() == 4
    assert [j.name() for j in handles.finger_joints] == ["joint_a", "joint_b"] * 2
    assert handles.object_joint.num_positions() == 3
    # The SDF joints carry their actuators (effort unlimited), in the order of q.
    actuated = [
        plant.get_joint_actuator(i).joint().index() for i in plant.GetJointActuatorIndices()
    ]
    assert actuated == [j.index() for j in handles.finger_joints]


def test_geometry_from_yaml(tmp_path):
    path = tmp_path / "hand.yaml"
    path.write_text("gravity_in_plane: 9.81\nfinger1_links: [0.1, 0.05]\n")
    geometry = load_hand_geometry(path)
    assert geometry.gravity_in_plane == 9.81 and geometry.finger1_links == (0.1, 0.05)
    assert load_hand_geometry("") == HandGeometry()
    with pytest.raises(ValueError, match="unknown HandGeometry fields"):
        load_hand_geometry("finger_radius: 0.004")


def test_geometry_rejects_bad_values():
    with pytest.raises(ValueError, match="fingertip_radius"):
        HandGeometry(fingertip_radius=0.02)
    with pytest.raises(ValueError, match="object_mass"):
        HandGeometry(object_mass=float("nan"))
    with pytest.raises(ValueError, match="contact_offset"):
        add_hand_and_object(MultibodyPlant(0.0), contact_offset=-1.0)


def test_grasp_map_rows():
    g = grasp_map(0.003)
    np.testing.assert_array_equal(g[:2], [[0, -1, 0, 1], [1, 0, -1, 0]])
    np.testing.assert_allclose(g[2], [0.0175, 0, 0.0175, 0.003])
    # The moment row is p x f of each column's force at its contact point (c2 = (-r0, -delta)).
    for col, point in zip(
        range(4), [(0.0175, 0), (0.0175, 0), (-0.0175, -0.003), (-0.0175, -0.003)], strict=True
    ):
        fx, fy = g[0, col], g[1, col]
        assert g[2, col] == pytest.approx(point[0] * fy - point[1] * fx)


@pytest.mark.parametrize("delta", np.linspace(*DELTA_RANGE, 7))
def test_pinv_and_null_space(delta):
    g = grasp_map(delta)
    np.testing.assert_allclose(g @ grasp_pinv(delta), np.eye(3), atol=1e-12)
    n = grasp_null_space(delta)
    assert n.shape == (4, 1)
    np.testing.assert_allclose(g @ n, 0.0, atol=1e-14)
    assert np.linalg.norm(n) == pytest.approx(1.0)
    assert n[1, 0] > 0 and n[3, 0] > 0  # squeezing pushes


@pytest.mark.parametrize("bad", [-0.0041, 0.0051, float("nan"), 5.0])
def test_grasp_map_rejects_delta_outside_Delta(bad):
    with pytest.raises(ValueError, match="delta"):
        grasp_map(bad)
    with pytest.raises(ValueError, match="delta"):
        grasp_null_space(np.array([0.0, bad]))


@pytest.mark.parametrize(("q", "x_o"), [(Q_EQ, XO_EQ), (Q_IC2, XO_IC2)], ids=["IC1", "IC2"])
def test_scene_graph_sees_the_fingertips_touch_the_object(q, x_o):
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.001)
    handles = add_hand_and_object(plant)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    set_hand_state(plant, plant_context, handles, q, x_o)
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    object_geometry = plant.GetCollisionGeometriesForBody(handles.object_body)[0]
    for body in handles.fingertip_bodies:
        (tip,) = plant.GetCollisionGeometriesForBody(body)
        distance = query.ComputeSignedDistancePairClosestPoints(tip, object_geometry).distance
        assert abs(distance) < 1e-9, inspector.GetName(tip)


def test_hand_mounted_on_a_frame_is_the_world_hand_moved_rigidly():
    """With ``parent_frame`` the same hand hangs on any frame (an arm's wrist): every fingertip
    sits where the world-fixed hand's does, moved by that frame's pose."""
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.tree import FixedOffsetFrame

    X_WP = RigidTransform(RollPitchYaw(0.3, -0.2, 1.1), [0.4, -0.1, 0.9])
    mounted = MultibodyPlant(0.0)
    palm = mounted.AddFrame(FixedOffsetFrame("palm", mounted.world_frame(), X_WP))
    mounted_handles = add_hand_and_object(mounted, HandGeometry(), parent_frame=palm)
    mounted.Finalize()
    fixed, fixed_handles = _plant()
    contexts = []
    for plant, handles in ((mounted, mounted_handles), (fixed, fixed_handles)):
        contexts.append(plant.CreateDefaultContext())
        set_hand_state(plant, contexts[-1], handles, Q_EQ, XO_EQ)
    for tip_mounted, tip_fixed in zip(
        mounted_handles.fingertip_frames, fixed_handles.fingertip_frames, strict=True
    ):
        p_mounted = tip_mounted.CalcPoseInWorld(contexts[0]).translation()
        p_fixed = tip_fixed.CalcPoseInWorld(contexts[1]).translation()
        np.testing.assert_allclose(p_mounted, X_WP @ p_fixed, atol=1e-12)


def test_gravity_along_the_plane_is_refused_for_a_mounted_hand():
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import FixedOffsetFrame

    plant = MultibodyPlant(0.0)
    palm = plant.AddFrame(FixedOffsetFrame("palm", plant.world_frame(), RigidTransform()))
    geometry = HandGeometry(gravity_in_plane=9.81)
    with pytest.raises(ValueError, match="gravity_in_plane"):
        add_hand_and_object(plant, geometry, parent_frame=palm)


def _proximity_material(material):
    """(stiffness, relaxation time, Hunt-Crossley dissipation) of every hand collision geometry."""
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3), DiagramBuilder())
    if material == "default":
        add_hand_and_object(plant)
    else:
        add_hand_and_object(plant, material=material)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    rows = []
    for geometry_id in inspector.GetAllGeometryIds(Role.kProximity):
        props = inspector.GetProximityProperties(geometry_id)
        rows.append(
            tuple(
                props.GetProperty("material", name) if props.HasProperty("material", name) else None
                for name in (
                    "point_contact_stiffness",
                    "relaxation_time",
                    "hunt_crossley_dissipation",
                )
            )
        )
    return rows


def test_contact_material_is_written_into_every_hand_geometry():
    """The point-contact compliance is the model's: parsed from the SDF proximity properties of
    the three collision geometries (the static files carry the default), exactly as given."""
    default = _proximity_material("default")
    assert default == [(1e4, 0.05, None)] * 3
    odd = ContactMaterial(
        point_contact_stiffness=12345.678901234567,
        relaxation_time=0.0123,
        hunt_crossley_dissipation=0.7,
    )
    assert _proximity_material(odd) == [(12345.678901234567, 0.0123, 0.7)] * 3
    assert _proximity_material(None) == [(None, None, None)] * 3


def test_bad_contact_material_is_refused():
    with pytest.raises(ValueError, match=r"point_contact_stiffness = -1\.0"):
        ContactMaterial(point_contact_stiffness=-1.0)
    with pytest.raises(ValueError, match="relaxation_time = nan"):
        ContactMaterial(relaxation_time=float("nan"))
    with pytest.raises(ValueError, match=r"hunt_crossley_dissipation = -0\.1"):
        ContactMaterial(hunt_crossley_dissipation=-0.1)
