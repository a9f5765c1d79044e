"""Demo configuration: the example YAML equals the embedded defaults, round-trips, and bad keys or
values give errors that name them (sims/config.py, sims/demo.py)."""

import pytest
from robust_dexterity.sims.arm_hand.study import ArmHandParams
from robust_dexterity.sims.config import dumps_typed, load_typed, loads_typed
from robust_dexterity.sims.demo.study import DEFAULT_CONFIG_FILE, DemoConfig, load_config


def test_example_config_equals_the_embedded_defaults():
    loaded = load_typed(DEFAULT_CONFIG_FILE, DemoConfig)
    assert dumps_typed(loaded) == dumps_typed(DemoConfig())


def test_round_trip_of_a_changed_config():
    config = DemoConfig()
    config.arm_hand.duration = 2.5
    config.arm_hand.arm.disturbance.kind = "random"
    config.kernels.lengths = [2.0]
    config.stages = ["kernels", "arm_hand"]
    text = dumps_typed(config)
    again = loads_typed(text, DemoConfig)
    assert dumps_typed(again) == text
    assert again.arm_hand.duration == 2.5
    assert again.arm_hand.arm.disturbance.kind == "random"
    assert again.stages == ["kernels", "arm_hand"]


def test_partial_file_overrides_only_its_fields(tmp_path):
    path = tmp_path / "partial.yaml"
    path.write_text("arm_hand:\n  duration: 1.5\n  hand:\n    squeeze: 4.0\n")
    config = load_config(path)
    assert config.arm_hand.duration == 1.5
    assert config.arm_hand.hand.squeeze == 4.0
    # Everything else keeps its default, including nested defaults next to the override.
    default = ArmHandParams()
    assert config.arm_hand.hand.move == default.hand.move
    assert config.arm_hand.arm.disturbance == default.arm.disturbance
    assert dumps_typed(config.arm_joint) == dumps_typed(DemoConfig().arm_joint)


def test_unknown_key_is_an_error_naming_it(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("arm_hand:\n  durration: 1.0\n")
    with pytest.raises(ValueError, match="durration"):
        load_config(path)


def test_bad_value_is_an_error_naming_it():
    with pytest.raises(ValueError, match="duration"):
        loads_typed("arm_hand: {duration: -1.0}", DemoConfig)
    with pytest.raises(ValueError, match="teleport"):
        loads_typed("stages: [kernels, teleport]", DemoConfig)
    with pytest.raises(ValueError, match="gentle"):
        loads_typed("arm_hand: {arm: {disturbance: {kind: gentle}}}", DemoConfig)


def test_missing_file_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="no configuration file"):
        load_config(tmp_path / "absent.yaml")


def test_drake_configs_nest_and_old_keys_are_unknown():
    """The plants' Drake configs are nested (MultibodyPlantConfig, SimulatorConfig): their fields
    load at the new paths, and the flat keys of before are unknown keys, named."""
    config = loads_typed(
        "arm_hand: {plant: {time_step: 0.002}}\n"
        "arm_joint: {multibody: {plant: {time_step: 0.0}, simulator: {max_step_size: 0.0005}}}",
        DemoConfig,
    )
    assert config.arm_hand.plant.time_step == 0.002
    assert config.arm_hand.plant.contact_model == "point"  # the nested default is kept
    assert config.arm_joint.multibody.plant.time_step == 0.0
    assert config.arm_joint.multibody.simulator.max_step_size == 0.0005
    assert config.arm_joint.multibody.simulator.integration_scheme == "runge_kutta3"
    # The hand's contact material nests too (models.hand.ContactMaterial).
    contact = loads_typed(
        "arm_hand: {hand: {contact: {point_contact_stiffness: 20000.0}}}", DemoConfig
    ).arm_hand.hand.contact
    assert (contact.point_contact_stiffness, contact.relaxation_time) == (2e4, 0.05)
    assert contact.hunt_crossley_dissipation is None
    for old in (
        "arm_hand: {time_step: 0.001}",
        "arm_joint: {multibody: {max_step: 0.001}}",
        "arm_hand: {hand: {contact_stiffness: 10000.0}}",
    ):
        with pytest.raises(ValueError, match=r"time_step|max_step|contact_stiffness"):
            loads_typed(old, DemoConfig)
    with pytest.raises(ValueError, match=r"plant\.time_step"):
        loads_typed("arm_hand: {plant: {time_step: 0.0}}", DemoConfig)
