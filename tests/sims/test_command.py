"""The one command shape (sims/command.py, sims/cli.py): every bad input a user can give is
rejected before any work, in one line that names the flag or the file, key and line and says what
is valid; Ctrl-C ends in one line with exit status 130; files are written atomically."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from robust_dexterity.sims import cli
from robust_dexterity.sims.common import write_json
from robust_dexterity.sims.config import load_params
from robust_dexterity.sims.demo.study import DemoConfig
from robust_dexterity.sims.viability.joint import JointStudyParams


def _error(capsys, argv) -> str:
    """Runs ``rdex argv``, which must fail with status 2 in exactly one line on stderr."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


# Each case: a real YAML file, the command, and what the one line must contain.
CONFIG_CASES = {
    "malformed": ("steps: [1, 2\n", ["viability", "joint"], ["line 2", "not valid YAML"]),
    "empty": ("", ["viability", "joint"], ["empty", "JointStudyParams"]),
    "scalar": ("42\n", ["viability", "joint"], ["line 1", "scalar '42'", "mapping"]),
    "list": ("- steps\n", ["viability", "joint"], ["line 1", "a list", "mapping"]),
    "steps_ten": ("seed: 1\nsteps: ten\n", ["viability", "joint"], ["line 2", "steps", "'ten'"]),
    "nested_scalar": ("arm: 3\n", ["arm-hand"], ["line 1", "arm", "ArmMotionParams"]),
    "unknown_key": ("stepz: 3\n", ["viability", "joint"], ["line 1", "'stepz'", "valid:"]),
    "bogus_gain": ("hand: {gain: bogus}\n", ["arm-hand"], ["hand.gain = 'bogus'", "nominal"]),
    "demo_dt_nan": ("single_joint:\n  dt: .nan\n", ["demo"], ["line 2", "dt = nan", "> 0"]),
    "arm_dt_nan": ("arm_joint:\n  dt: .nan\n", ["demo"], ["line 2", "dt = nan"]),
}


@pytest.mark.parametrize("case", sorted(CONFIG_CASES))
def test_bad_config_file_is_one_line_naming_file_line_and_key(case, tmp_path, capsys):
    text, command, expected = CONFIG_CASES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    err = _error(capsys, [*command, "--config", str(path), "--out", str(out)])
    assert f"--config {path}" in err
    for piece in expected:
        assert piece in err, err
    assert not any(out.rglob("*.json"))  # nothing ran


def test_binary_config_file(tmp_path, capsys):
    path = tmp_path / "garbage.yaml"
    path.write_bytes(bytes(range(256)) * 4)
    err = _error(capsys, ["viability", "joint", "--config", str(path), "--out", str(tmp_path)])
    assert f"--config {path}" in err and "binary" in err


def test_missing_config_file(tmp_path, capsys):
    err = _error(capsys, ["kernel", "gilbert-tan", "--config", str(tmp_path / "absent.yaml")])
    assert "absent.yaml: no such file" in err


def test_demo_config_error_leaves_an_existing_report_untouched(tmp_path, capsys):
    report = tmp_path / "report.html"
    report.write_text("<html>the previous report</html>")
    before = report.stat().st_mtime_ns
    path = tmp_path / "nan.yaml"
    path.write_text("single_joint:\n  dt: .nan\n")
    _error(capsys, ["demo", "--config", str(path), "--out", str(tmp_path)])
    assert report.read_text() == "<html>the previous report</html>"
    assert report.stat().st_mtime_ns == before


def test_layers_apply_in_order_defaults_config_set_flags(tmp_path):
    path = tmp_path / "joint.yaml"
    path.write_text("steps: 7\nseed: 3\nw_ratio: 0.2\n")
    params = load_params(
        JointStudyParams,
        config=path,
        sets=["seed: 4", "w_ratio: 0.25"],
        flags={"w_ratio": ("--w-ratio 0.3", 0.3)},
    )
    assert (params.steps, params.seed, params.w_ratio) == (7, 4, 0.3)
    assert params.q_max == JointStudyParams().q_max
    nested = load_params(DemoConfig, sets=["arm_hand: {hand: {gain: nominal}}"])
    assert nested.arm_hand.hand.gain == "nominal"
    assert nested.arm_hand.hand.squeeze == DemoConfig().arm_hand.hand.squeeze


def test_bad_set_text_names_the_set(tmp_path, capsys):
    err = _error(capsys, ["viability", "joint", "--set", "w_ratio: 2", "--out", str(tmp_path)])
    assert "--set 'w_ratio: 2'" in err and "[0, 1)" in err


# Values that used to fail only after seconds of work, or with internal names.
FLAG_CASES = {
    "synth_beta": (["synth", "--beta", "1"], ["--beta 1", "(0, 1)"]),
    "synth_validate": (["synth", "--validate", "-1"], ["--validate -1", ">= 0"]),
    "synth_workers": (["synth", "--workers", "0"], ["--workers 0", ">= 1"]),
    "montecarlo_seed": (["hand", "montecarlo", "--seed", "-1"], ["--seed -1", ">= 0"]),
    "double_pendulum_0": (["kernel", "double-pendulum", "--sims", "0"], ["--sims 0", ">= 1"]),
    "double_pendulum_neg": (["kernel", "double-pendulum", "--sims", "-1"], ["--sims -1"]),
    "hand_sim_delta_mm": (["hand", "sim", "--delta", "9"], ["--delta 9", "mm", "[-4, 5] mm"]),
    "joint_steps": (["viability", "joint", "--steps", "0"], ["--steps 0", "positive integer"]),
    "arm_hand_duration": (["arm-hand", "--duration", "-1"], ["--duration -1", "> 0"]),
    "no_meshcat_view": (["kernel", "pendulum", "--meshcat"], ["--meshcat", "no 3-D view"]),
}


@pytest.mark.parametrize("case", sorted(FLAG_CASES))
def test_bad_flag_is_rejected_before_any_work_naming_the_flag(case, tmp_path, capsys):
    argv, expected = FLAG_CASES[case]
    start = time.perf_counter()
    err = _error(capsys, [*argv, "--out", str(tmp_path)])
    assert time.perf_counter() - start < 5.0  # no synthesis, no simulation ran
    for piece in expected:
        assert piece in err, err
    assert "np.float64" not in err and "time_step" not in err


def test_out_is_a_regular_file(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("not a folder")
    err = _error(capsys, ["kernel", "gilbert-tan", "--out", str(target)])
    assert f"--out {target}: is a file" in err
    assert target.read_text() == "not a folder"


def test_out_below_a_regular_file(tmp_path, capsys):
    (tmp_path / "a_file").write_text("")
    err = _error(capsys, ["kernel", "gilbert-tan", "--out", str(tmp_path / "a_file" / "x")])
    assert "as a file in its way" in err


def test_out_not_writable(tmp_path, capsys, monkeypatch):
    # Tests run as root, for whom chmod makes nothing read-only: the check asks os.access, as it
    # would answer for a user without write permission.
    real_access = os.access
    monkeypatch.setattr(
        os, "access", lambda p, mode: False if Path(p) == tmp_path else real_access(p, mode)
    )
    err = _error(capsys, ["kernel", "gilbert-tan", "--out", str(tmp_path)])
    assert "not writable" in err


def test_gain_cache_a_file(tmp_path, capsys):
    (tmp_path / "gains").write_text("")
    err = _error(capsys, ["hand", "sim", "--controller", "nominal", "--out", str(tmp_path)])
    assert "gains is a file" in err
    (tmp_path / "gains").unlink()
    (tmp_path / "gains" / "feas.json").mkdir(parents=True)
    err = _error(capsys, ["synth", "--controller", "feas", "--out", str(tmp_path)])
    assert "feas.json is not a regular file" in err


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.startswith("rdex ")


def test_every_command_has_the_shared_flags(capsys):
    for group, (module_name, _) in cli.COMMAND_GROUPS.items():
        module = __import__(module_name, fromlist=["_"])
        subs = [[]] if hasattr(module, "COMMAND") else [[s] for s in module.COMMANDS]
        for sub in subs:
            with pytest.raises(SystemExit):
                cli.main([group, *sub, "--help"])
            text = capsys.readouterr().out
            for flag in ("--out", "--json", "--meshcat", "--no-hold", "--config", "--set"):
                assert flag in text, (group, sub, flag)


def test_ctrl_c_is_one_line_and_exit_130(tmp_path):
    """A real SIGINT to a real `rdex` process in the middle of its work."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    # Long enough (minutes) that the interrupt always lands in the middle of the work.
    argv = ["viability", "joint", "--steps", "20000", "--plant", "multibody", "--no-progress"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "robust_dexterity.sims.cli", *argv, "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
    )
    # Wait until the work has started (the output folder exists), then interrupt.
    deadline = time.monotonic() + 60
    while not (tmp_path / "viability_joint").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    assert stderr.strip() == "rdex viability joint: interrupted"
    assert not (tmp_path / "viability_joint" / "single_joint.json").exists()


_READER = """
import json, sys, time
path, end = sys.argv[1], time.monotonic() + float(sys.argv[2])
seen = bad = 0
while time.monotonic() < end:
    try:
        text = open(path).read()
    except FileNotFoundError:
        continue
    seen += 1
    try:
        json.loads(text)
    except ValueError:
        bad += 1
print(seen, bad)
"""


def test_json_writes_are_atomic_for_a_racing_reader(tmp_path):
    """A second process reads the file while this one rewrites it: never a partial file."""
    path = tmp_path / "result.json"
    payload = {"rows": [[float(i)] * 50 for i in range(300)]}  # ~100 kB
    write_json(path, payload)
    reader = subprocess.Popen(
        [sys.executable, "-c", _READER, str(path), "2"], stdout=subprocess.PIPE, text=True
    )
    writes = 0
    while reader.poll() is None:  # rewrite for as long as the reader reads
        write_json(path, payload)
        writes += 1
    seen, bad = map(int, reader.communicate(timeout=30)[0].split())
    assert writes > 5 and seen > 5
    assert bad == 0
    assert json.loads(path.read_text()) == payload
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary file left behind


def test_standalone_run_does_not_replace_figures_the_report_links(tmp_path, capsys):
    kernels = tmp_path / "kernels"
    kernels.mkdir()
    figure = kernels / "kernel_gilbert_tan.png"
    figure.write_bytes(b"the report's figure")
    (tmp_path / "report.html").write_text("<img src='kernels/kernel_gilbert_tan.png'>")
    assert cli.main(["kernel", "gilbert-tan", "--out", str(tmp_path)]) == 0
    assert figure.read_bytes() == b"the report's figure"
    assert (kernels / "standalone" / "kernel_gilbert_tan.png").stat().st_size > 1000
    assert "standalone" in capsys.readouterr().err


def test_argparse_errors_are_one_line(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["arm-hand", "--controller", "nope"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "--controller" in err and "'scenario', 'stand_in'" in err
