"""The command line lists every command group and each group builds its own parser."""

import pytest
from robust_dexterity.sims import cli


def test_help_lists_every_group(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for name in cli.COMMAND_GROUPS:
        assert name in text


@pytest.mark.parametrize("group", sorted(cli.COMMAND_GROUPS))
def test_group_help(group, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main([group, "--help"])
    assert exit_info.value.code == 0
    assert group in capsys.readouterr().out


def test_unknown_command_is_an_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["no-such-command"])
    assert exit_info.value.code == 2
    assert "no-such-command" in capsys.readouterr().err
