"""The example of docs/robot_filter.md runs as printed and keeps every joint inside its limits."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

DOC = Path(__file__).resolve().parents[2] / "docs" / "robot_filter.md"


def test_the_documented_example_runs_and_respects_the_limits():
    text = DOC.read_text()
    block = re.search(
        r"<!-- example:start -->\n```python\n(.*?)```\n<!-- example:end -->", text, re.S
    )
    assert block is not None, "docs/robot_filter.md lost its example markers"
    code = block.group(1)
    assert len(code.strip().splitlines()) <= 25
    namespace: dict = {}
    exec(compile(code, str(DOC), "exec"), namespace)
    simulator, plant, f = namespace["simulator"], namespace["plant"], namespace["f"]
    assert simulator.get_context().get_time() == 3.0
    x = plant.get_state_output_port().Eval(plant.GetMyContextFromRoot(simulator.get_context()))
    lim = f.joints.limits
    q = x[:6]
    # The controller pushes every joint up; the filter holds each inside its limits (the 1 ms
    # computed torque leaves a small gap: a millirad of slack).
    assert np.all(q <= lim.q_max + 1e-3) and np.all(q >= lim.q_min - 1e-3)
    assert q[2] > lim.q_max[2] - 0.05  # the elbow was pushed onto its limit
