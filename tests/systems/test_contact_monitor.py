"""The contact monitor reports, per fingertip, the force on the object of Drake's ContactResults
split into its normal and tangential parts, the slip speed and the contact flag."""

import numpy as np
from pydrake.systems.analysis import Simulator
from robust_dexterity.models.hand import set_hand_state
from robust_dexterity.sims.hand.closed_loop import ClosedLoopConfig, build_closed_loop
from robust_dexterity.sims.hand.gains import controller_params, nominal_gain
from robust_dexterity.systems.contact_monitor import FIELDS_PER_CONTACT


def _expected(results, tips, object_body) -> np.ndarray:
    """The monitor's output from the contact results, written with numpy."""
    total, normal = np.zeros((len(tips), 3)), np.zeros((len(tips), 3))
    slip, touching = np.zeros(len(tips)), np.zeros(len(tips))
    for k in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(k)
        a, b = info.bodyA_index(), info.bodyB_index()
        tip = a if b == object_body else b
        i = tips.index(tip)
        total[i] += (1.0 if b == object_body else -1.0) * info.contact_force()
        normal[i] += info.point_pair().nhat_BA_W
        slip[i] = max(slip[i], info.slip_speed())
        touching[i] = 1.0
    rows = []
    for i in range(len(tips)):
        n = normal[i] / np.linalg.norm(normal[i])
        f_along = total[i] @ n
        f_t = np.linalg.norm(total[i] - f_along * n)
        rows.append([abs(f_along), f_t, slip[i], touching[i], *total[i, :2]])
    return np.array(rows)


def test_monitor_splits_each_fingertip_force_of_the_contact_results():
    config = ClosedLoopConfig(ic=1, delta=0.002, duration=0.3, move_start=0.05)
    diagram, handles = build_closed_loop(config, controller_params(nominal_gain()))
    context = diagram.CreateDefaultContext()
    plant_context = handles.plant.GetMyMutableContextFromRoot(context)
    set_hand_state(handles.plant, plant_context, handles.hand, config.q0, config.x_o0)
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    monitor = diagram.GetSubsystemByName("contact_monitor")
    monitor_context = monitor.GetMyContextFromRoot(context)
    tips = [body.index() for body in handles.hand.fingertip_bodies]
    object_body = handles.hand.object_body.index()
    for t in np.linspace(0.02, config.duration, 15):
        simulator.AdvanceTo(t)
        results = monitor.get_input_port().Eval(monitor_context)
        assert results.num_point_pair_contacts() == 2  # one per fingertip, both touching
        got = monitor.get_output_port().Eval(monitor_context).reshape(2, FIELDS_PER_CONTACT)
        want = _expected(results, tips, object_body)
        np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-15)
        assert (got[:, 0] > 0.05).all() and (got[:, 3] == 1.0).all()
