"""Our packages resolve, and parsing works offline under DRAKE_ALLOW_NETWORK without downloads."""

import os
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from robust_dexterity import models

BOX_SDF = (
    '<?xml version="1.0"?><sdf version="1.7"><model name="box"><link name="box"><visual name="v">'
    "<geometry><box><size>0.1 0.1 0.1</size></box></geometry></visual></link></model></sdf>"
)


def _run_offline(code: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "TEST_TMPDIR"}
    env["DRAKE_ALLOW_NETWORK"] = "meshcat"
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_make_parser_works_offline_and_never_downloads():
    result = _run_offline(
        f"""
        from pydrake.multibody.plant import MultibodyPlant
        from robust_dexterity import models
        plant = MultibodyPlant(0.001)
        parser = models.make_parser(plant)
        print(len(parser.AddModelsFromString('''{BOX_SDF}''', "sdf")))
        other_plant = MultibodyPlant(0.0)
        try:
            models.make_parser(other_plant).AddModels(
                url="package://drake_models/iiwa_description/urdf/iiwa14_no_collision.urdf")
        except Exception as err:
            print("refused:", "resolved to" in str(err))
        """
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["1", "refused:", "True"], result.stdout + result.stderr


def test_plain_parser_fails_offline_in_this_drake():
    # The reason make_parser exists. If Drake makes drake_models lazy, this fails: then the
    # placeholder can go.
    result = _run_offline(
        """
        from pydrake.multibody.parsing import Parser
        from pydrake.multibody.plant import MultibodyPlant
        Parser(MultibodyPlant(0.0))
        """
    )
    assert result.returncode != 0
    assert "drake_models" in result.stderr


def test_our_packages_are_registered():
    from pydrake.multibody.plant import MultibodyPlant

    package_map = models.make_parser(MultibodyPlant(0.0)).package_map()
    assert package_map.GetPath(models.PACKAGE_NAME).rstrip("/") == str(models.MODELS_DIR)
    assert (models.example_robot_data_dir() / "robots" / "baxter_description").is_dir()
    assert package_map.Contains(models.EXAMPLE_ROBOT_DATA)


def _hand_trajectory() -> np.ndarray:
    """0.2 s of the hand plant (SAP, 1 ms, ``add_hand_and_object``) squeezing the object at the
    paper's equilibrium grasp (so contact, friction and inertia all act)."""
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource
    from robust_dexterity.models import hand
    from robust_dexterity.synthesis.hand_dynamics import equilibrium_torques, inverse_kinematics

    builder = DiagramBuilder()
    config = MultibodyPlantConfig(time_step=1e-3, discrete_contact_approximation="sap")
    plant, _ = AddMultibodyPlant(config, builder)
    handles = hand.add_hand_and_object(plant)
    plant.Finalize()
    squeeze = builder.AddSystem(ConstantVectorSource(equilibrium_torques(hand.XO_EQ, 0.0, 0.2)))
    builder.Connect(squeeze.get_output_port(), plant.get_actuation_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    hand.set_hand_state(
        plant,
        plant.GetMyMutableContextFromRoot(context),
        handles,
        inverse_kinematics(hand.XO_EQ),
        hand.XO_EQ,
    )
    simulator = Simulator(diagram, context)
    states = []
    for step in range(1, 201):
        simulator.AdvanceTo(1e-3 * step)
        states.append(
            plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(simulator.get_context()))
        )
    return np.array(states)


def test_sdf_parsed_from_its_text_is_the_plant_parsed_from_its_file(monkeypatch):
    from robust_dexterity.models import hand

    from_text = _hand_trajectory()
    # The same hand with its files handed to Drake's own file parser.
    monkeypatch.setattr(
        hand, "add_package_sdf", lambda parser, rel: parser.AddModels(url=models.package_url(rel))
    )
    from_file = _hand_trajectory()
    assert np.ptp(from_file, axis=0).max() > 1e-6  # the grasp settled: the state moved
    np.testing.assert_array_equal(from_text, from_file)


def test_add_package_sdf_refuses_relative_uris_and_missing_files(tmp_path):
    from pydrake.multibody.plant import MultibodyPlant

    mesh_model = tmp_path / "meshed.sdf"
    mesh_model.write_text(
        BOX_SDF.replace("<box><size>0.1 0.1 0.1</size></box>", "<mesh><uri>box.obj</uri></mesh>")
    )
    relative = os.path.relpath(mesh_model, models.MODELS_DIR)
    parser = models.make_parser(MultibodyPlant(0.0))
    with pytest.raises(
        ValueError, match=re.escape("meshed.sdf has a <uri> that is not a package:// URL")
    ):
        models.add_package_sdf(parser, relative)
    with pytest.raises(FileNotFoundError, match=re.escape("no_such_model.sdf")):
        models.add_package_sdf(parser, "no_such_model.sdf")
