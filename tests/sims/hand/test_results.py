"""The hand studies' typed results (sims/hand/results.py) have the JSON of the dicts the studies
built before: the same keys in the same order and the same values (the dict-building of before
is kept here, on the same inputs)."""

from __future__ import annotations

import json
import math

import numpy as np
from robust_dexterity.models.hand import Q_EQ, Q_IC2, XO_EQ, XO_IC2, HandGeometry
from robust_dexterity.sims import cli
from robust_dexterity.sims.common import to_jsonable
from robust_dexterity.sims.hand import faults, montecarlo
from robust_dexterity.sims.hand.figures import run_figures
from robust_dexterity.sims.hand.montecarlo import clopper_pearson
from robust_dexterity.sims.hand.results import FirstFailure, MonteCarloResult, MonteCarloRun
from robust_dexterity.sims.hand.scene import GRASPS, hand_clearances, hand_info, motion_paths
from robust_dexterity.sims.hand.section import closed_loop_section
from robust_dexterity.synthesis.grasp import DELTA_RANGE, G_HAT, G_HAT_PINV, N_G_HAT
from robust_dexterity.synthesis.hand_dynamics import (
    OperatingPoints,
    equilibrium_torques,
    linearize,
    object_level_terms,
)
from robust_dexterity.synthesis.lipschitz import (
    PAPER_L_XI,
    estimate_lipschitz,
    lemma1_constraint_constants,
    lemma1_lipschitz,
)
from robust_dexterity.synthesis.scenarios import (
    F_N_NOMINAL,
    NORMAL_FORCE_RANGE,
    POSE_BOX,
    Q_BOX,
    Y_RANGE,
    delta_grid,
    sample_scenarios,
)


def _same_json(new, old) -> None:
    """Equal as JSON, key order included (json.dumps keeps the order)."""
    assert json.dumps(to_jsonable(new)) == json.dumps(to_jsonable(old))


def _old_grasp_points(q, x_o, geometry: HandGeometry) -> dict:
    """The planar points of a grasp in mm: each finger's [base, middle joint, fingertip centre]
    and the object's four corners, so the drawing can be checked numerically."""
    points = geometry.finger_points(q) * 1e3
    return {
        "finger_1": points[0].tolist(),
        "finger_2": points[1].tolist(),
        "object_corners": (geometry.object_corners(x_o) * 1e3).tolist(),
    }


def _old_hand_info(
    *, lipschitz_samples: int = 2000, acceptance_samples: int = 20000, seed: int = 0
):
    """sims/hand/scene.py's hand_info as it built its dict before its result was typed."""

    geometry = HandGeometry()
    terms = object_level_terms(XO_EQ)
    grid = delta_grid()
    tau_eq = equilibrium_torques(XO_EQ, 0.0, F_N_NOMINAL)
    (a,), (b,), (v,) = linearize(OperatingPoints(XO_EQ, tau_eq, 0.0))
    xi = sample_scenarios("xi", acceptance_samples, seed)
    lipschitz = {
        units: estimate_lipschitz(lipschitz_samples, seed, units) for units in ("paper", "SI")
    }
    theta = math.radians(30.0)  # the paper's D-region angle (Sec. IV-C)
    paper = lipschitz["paper"]
    return {
        "geometry": geometry,
        "masses_kg": {
            "links": geometry.link_masses,
            "object": geometry.object_mass,
            "object_izz": geometry.object_inertia,
        },
        "grasps": {
            "q_eq": Q_EQ,
            "x_o_eq": XO_EQ,
            "q_ic2": Q_IC2,
            "x_o_ic2": XO_IC2,
            "mount_tilt_deg": math.degrees(geometry.mount_tilt),
            **{name: _old_grasp_points(q, x_o, geometry) for name, (q, x_o) in GRASPS.items()},
        },
        "clearances_mm_along_motions": {
            name: {k: v * 1e3 for k, v in hand_clearances(geometry, poses).items()}
            for name, poses in motion_paths().items()
        },
        "grasp_map_G0": G_HAT,
        "grasp_pinv_G0": G_HAT_PINV,
        "grasp_null_space_G0": N_G_HAT[:, 0],
        "at_equilibrium": {
            "J_h": terms.J_h,
            "M_object_level": terms.M,
            "tau_eq": tau_eq,
            "squeeze_normal_force_N": F_N_NOMINAL,
            "A": a,
            "B": b,
            "V": v,
            "eig_A_real_imag": [[e.real, e.imag] for e in np.linalg.eigvals(a)],
        },
        "sets": {
            "Delta_m": DELTA_RANGE,
            "delta_grid_points": len(grid),
            "q_box_rad": np.stack(Q_BOX, axis=-1),
            "object_y_m": Y_RANGE,
            "pose_proposal_box": np.stack(POSE_BOX, axis=-1),
            "normal_force_N": NORMAL_FORCE_RANGE,
            "xi_acceptance_rate": xi.acceptance_rate,
            "xi_acceptance_samples": acceptance_samples,
        },
        "lipschitz": {
            units: {
                "L_A": est.L_A,
                "L_A_tilde": est.L_A_tilde,
                "L_B": est.L_B,
                "samples": est.n_samples,
                "safety_factor": est.safety_factor,
            }
            for units, est in lipschitz.items()
        },
        "lemma1_paper_units_mu1_theta30": {
            "L": lemma1_lipschitz(paper.L_A_tilde, paper.L_B, 1.0, theta),
            "L_1_L_2_L_3": lemma1_constraint_constants(paper.L_A_tilde, paper.L_B, 1.0, theta),
        },
        "paper_L_xi": PAPER_L_XI,
    }


def test_hand_info_has_the_json_of_the_old_dict():
    kwargs = {"lipschitz_samples": 50, "acceptance_samples": 500, "seed": 1}
    info = hand_info(**kwargs)
    _same_json(info, _old_hand_info(**kwargs))
    assert info.grasps.IC1.finger_1[0][0] > info.grasps.IC1.finger_2[0][0]
    assert info.lipschitz["SI"].samples == 50


# montecarlo.py's summary of before, on row dicts.
def _old_rates(rows: list[dict]) -> dict:
    n = len(rows)
    out = {"runs": n}
    for key in ("success", "grasp_kept"):
        k = sum(bool(r[key]) for r in rows)
        out[f"{key}_rate"] = k / n if n else math.nan
        out[f"{key}_ci99"] = clopper_pearson(k, n)
    rms = np.array([r["rms_position_error_mm"] or math.inf for r in rows if r["completed"]])
    rms = rms[np.isfinite(rms)]
    if rms.size:
        q5, q50, q95 = np.percentile(rms, [5, 50, 95])
        out["rms_position_error_mm"] = {
            "mean": float(rms.mean()),
            "p5": float(q5),
            "median": float(q50),
            "p95": float(q95),
            "max": float(rms.max()),
            "runs_with_a_value": int(rms.size),
        }
    else:
        out["rms_position_error_mm"] = None
    return out


def _old_summarize(rows: list[dict], controllers) -> dict:
    summary = {}
    for name in controllers:
        mine = [r for r in rows if r["controller"] == name]
        summary[name] = {
            **_old_rates(mine),
            "by_ic": {
                f"IC{ic}": _old_rates([r for r in mine if r.get("ic", 1) == ic]) for ic in (1, 2)
            },
        }
    return summary


def _old_ic2_statement(summary: dict, controller: str = "delta") -> dict:
    if controller not in summary:
        return {"verdict": "not run", "controller": controller}
    ic2 = summary[controller]["by_ic"]["IC2"]
    n = ic2["runs"]
    lost = n - round(ic2["grasp_kept_rate"] * n) if n else 0
    low, high = clopper_pearson(lost, n)
    verdict = "reproduced" if low > 0.5 else "refuted" if high < 0.5 else "inconclusive"
    return {
        "controller": controller,
        "ic2_runs": n,
        "ic2_grasp_lost": lost,
        "ic2_grasp_lost_rate": lost / n if n else math.nan,
        "ic2_grasp_lost_ci99": (low, high),
        "verdict": verdict,
    }


_ROW_KEYS = (
    "completed",
    "failure",
    "success",
    "grasp_kept",
    "rms_position_error_mm",
    "rms_angle_error_deg",
    "final_position_error_mm",
    "max_cone_ratio",
    "slip_mm",
)


def _row(index, controller, ic, *, completed=True, success=True, kept=True, rms=1.0):
    """A run's row as run_case built it before (metrics.get(k): None where a failed run had none)."""
    metrics = {"completed": completed, "failure": None if completed else "no grasp"}
    metrics |= {"success": success, "grasp_kept": kept}
    if completed:
        metrics |= {"rms_position_error_mm": rms, "rms_angle_error_deg": 0.5}
        metrics |= {"final_position_error_mm": 0.2, "max_cone_ratio": 0.4, "slip_mm": 0.1}
    return {
        "index": index,
        "controller": controller,
        "ic": ic,
        "delta_mm": 0.25 * index,
        "initial_pose": [0.0, 0.05 + 1e-3 * index, 0.01],
        **{k: metrics.get(k) for k in _ROW_KEYS},
    }


def test_monte_carlo_result_has_the_json_of_the_old_dict():
    rows = [
        _row(0, "delta", 1, rms=1.5),
        _row(1, "delta", 2, success=False, kept=False, rms=7.0),
        _row(2, "delta", 1, completed=False, success=False, kept=False),
        _row(3, "delta", 2, rms=math.inf),
        _row(4, "nominal", 1, completed=False, success=False, kept=False),
        _row(5, "nominal", 2, success=False, rms=3.0),
    ]
    controllers = ("delta", "nominal")
    typed_rows = [MonteCarloRun(**r) for r in rows]
    summary = montecarlo.summarize(typed_rows, controllers)
    old_summary = _old_summarize(rows, controllers)
    assert summary["nominal"].by_ic["IC1"].rms_position_error_mm is None  # no finite RMS
    for backend in (
        {"backend": "serial", "workers": 1},
        {"backend": "dask", "scheduler": "tcp://x"},
    ):
        for controller in ("delta", "absent"):
            new = MonteCarloResult(
                runs=3,
                seed=7,
                duration_s=0.5,
                controllers=list(controllers),
                **backend,
                summary=summary,
                ic2_statement=montecarlo.ic2_statement(summary, controller),
                rows=typed_rows,
            )
            old = {
                "runs": 3,
                "seed": 7,
                "duration_s": 0.5,
                "controllers": list(controllers),
                **backend,
                "summary": old_summary,
                "ic2_statement": _old_ic2_statement(old_summary, controller),
                "rows": rows,
            }
            _same_json(new, old)


def test_figures_result_has_the_json_of_the_old_dict(tmp_path):
    """A short real run of Figs. 2-6 (nominal gain): the JSON's keys
    in the order run_figures wrote them before, and the section reads the typed result."""
    result = run_figures(tmp_path, duration=0.3, controllers=("nominal",), progress=False)
    payload = to_jsonable(result)
    assert list(payload) == ["figures", "metrics", "skipped_controllers", "strobe_controller"]
    assert list(payload["figures"]) == ["fig2", "fig5", "fig3", "fig6", "fig4"]
    entry = result.metrics["nominal"]
    # The dict-building of before, on the same values.
    old_entry = {}
    for ic, metrics in ((1, entry.ic1), (2, entry.ic2)):
        for label in ("design", "implemented"):
            key = f"ic{ic}_{label}_max_pole_real"
            old_entry[key] = getattr(entry, key)
        old_entry[f"ic{ic}"] = metrics
    old = {
        "figures": result.figures,
        "metrics": {"nominal": old_entry},
        "skipped_controllers": result.skipped_controllers,
        "strobe_controller": "nominal",
    }
    _same_json(result, old)
    assert entry.ic1["completed"] and entry.ic2["completed"]
    written = json.loads((tmp_path / "hand" / "closed_loop_metrics.json").read_text())
    assert written == json.loads(json.dumps(payload))
    section = closed_loop_section(result, tmp_path / "hand")
    assert [row[:2] for row in section.tables[0].rows] == [["nominal", "ic1"], ["nominal", "ic2"]]
    assert len(section.figures) == 5


def _old_fault_summary(rows: list[dict]) -> dict:
    """faults.summarize of before, on row dicts."""
    out = {}
    for kind in dict.fromkeys(r["fault"] for r in rows):
        mine = [r for r in rows if r["fault"] == kind]
        n, k = len(mine), sum(bool(r["success"]) for r in mine)
        kept = sum(bool(r["grasp_kept"]) for r in mine)
        levels = sorted({r["level"] for r in mine})
        out[kind] = {
            "runs": n,
            "levels": levels,
            "success_rate": k / n,
            "success_interval": faults.clopper_pearson(k, n),
            "grasp_kept_rate": kept / n,
            "grasp_kept_interval": faults.clopper_pearson(kept, n),
        }
    return out


def test_faults_result_has_the_json_of_the_old_dict(tmp_path, capsys):
    """`rdex hand faults` on one short case per fault, without bisection: its JSON is the dict
    run_faults and the command built before, and the text report reads the typed result."""
    argv = ["hand", "faults", "--runs", "1", "--duration", "0.3", "--workers", "1"]
    argv += ["--controller", "nominal", "--no-bisect", "--out", str(tmp_path), "--json"]
    assert cli.main(argv) == 0
    payload = json.loads(capsys.readouterr().out)
    rows = payload["rows"]
    assert [r["fault"] for r in rows] == ["none", *faults.FAULTS]
    keep = ("completed", "failure", "success", "grasp_kept", "rms_position_error_mm", "slip_mm")
    assert all(list(r) == ["fault", "level", "index", *keep] for r in rows)
    peak = payload["nominal_peak_torque_Nm"]
    old = {
        "runs": 1,
        "seed": 0,
        "duration_s": 0.3,
        "nominal_peak_torque_Nm": peak,
        "bisections": faults.BISECTIONS,
        "campaign_levels": {
            **faults.CAMPAIGN_LEVELS,
            "saturation": 0.5 * peak,
            "contact": list(DELTA_RANGE),
        },
        "confidence": faults.CONFIDENCE,
        "backend": "serial",
        "workers": 1,
        "summary": _old_fault_summary(rows),
        "first_failure": [],
        "rows": rows,
        "controller": payload["controller"],
    }
    assert json.dumps(payload) == json.dumps(to_jsonable(old))
    assert json.loads((tmp_path / "hand" / "faults.json").read_text()) == payload
    # A bisection's entry and the text report, from the typed result.
    found = FirstFailure("delay", 7.0, 6.0, 8, "")
    _same_json(found, {"fault": "delay", "first_failure": 7.0, "last_success": 6.0,
                       "evaluations": 8, "note": ""})  # fmt: skip
    result = faults.FaultsResult(
        **{k: v for k, v in payload.items() if k not in ("summary", "rows", "campaign_levels")},
        campaign_levels=faults.CampaignLevels(**payload["campaign_levels"]),
    )
    result.summary = faults.summarize([faults.FaultRun(**r) for r in rows])
    result.first_failure = [found]
    text = faults.format_report(result)
    assert text.splitlines()[1].startswith("none") and "first failure delay" in text


def test_synth_report_has_the_json_of_the_old_dict(tmp_path, capsys):
    """`rdex synth` on C^Delta with a small validation: the printed report has the keys of the
    dict of before, in order, and the written file is the same report without its own path."""
    export = tmp_path / "v.npz"
    argv = ["synth", "--controller", "delta", "--validate", "50", "--no-progress", "--json"]
    assert cli.main([*argv, "--export-validation", str(export), "--out", str(tmp_path)]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert list(payload) == [
        "controllers",
        "config",
        "sample_sizes",
        "validation_export",
        "validation",
        "validation_figure",
        "report_file",
    ]
    assert payload["sample_sizes"] == {}  # C^Delta's N is its grid, not a theorem's
    meta = payload["controllers"]["delta"]
    assert list(meta)[-3:] == ["wall_time_s", "gain", "file"] and meta["N"] == 46
    assert payload["validation_export"] == str(export)
    assert payload["validation"][0]["samples"] == 50 and "poles" not in payload["validation"][0]
    assert payload["report_file"] == str(tmp_path / "synth_report.json")
    written = json.loads((tmp_path / "synth_report.json").read_text())
    assert json.dumps(written) == json.dumps(
        {k: v for k, v in payload.items() if k != "report_file"}
    )
    # Without --validate the optional entries are absent, as before.
    assert (
        cli.main(
            ["synth", "--controller", "delta", "--no-progress", "--json", "--out", str(tmp_path)]
        )
        == 0
    )
    assert list(json.loads(capsys.readouterr().out)) == [
        "controllers",
        "config",
        "sample_sizes",
        "report_file",
    ]


def test_hand_model_stage_reads_the_typed_hand_info(tmp_path):
    from robust_dexterity.sims.hand.params import HandModelParams
    from robust_dexterity.sims.hand.section import hand_model_stage
    from robust_dexterity.sims.report import StageContext, fmt

    params = HandModelParams(lipschitz_samples=50, acceptance_samples=500, seed=1, replay=False)
    section = hand_model_stage(StageContext(out=tmp_path, quick=True, meshcat=None), params)
    assert "(50 samples, safety factor" in section.text
    assert [c.source for c in section.comparisons] == [fmt(v) for v in PAPER_L_XI]
    written = json.loads((tmp_path / "hand" / "hand_info.json").read_text())
    assert written == json.loads(
        json.dumps(
            to_jsonable(_old_hand_info(lipschitz_samples=50, acceptance_samples=500, seed=1))
        )
    )
