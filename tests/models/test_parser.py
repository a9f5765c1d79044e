"""Our packages resolve, and parsing works offline under DRAKE_ALLOW_NETWORK without downloads."""

import os
import subprocess
import sys
import textwrap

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
