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
