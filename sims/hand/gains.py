"""Where a hand controller's gain comes from: the gain files of the scenario syntheses (one per
controller under ``<out>/gains``, reused while their spec hash matches) and the nominal reference
gain, converted to SI for ``ObjectControllerParams``."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
from robust_dexterity.models.hand import XO_EQ, HandGeometry
from robust_dexterity.sims.common import write_json
from robust_dexterity.synthesis.controllers import (
    CONTROLLERS,
    N_INPUT,
    N_STATE,
    ControllerGains,
    SynthesisConfig,
    check_controller_name,
    model_fingerprint,
    spec_hash,
    synthesize,
    synthesize_max_decay,
)
from robust_dexterity.synthesis.hand_dynamics import object_level_terms
from robust_dexterity.synthesis.scenarios import PAPER_INPUT_SCALE, PAPER_STATE_SCALE
from robust_dexterity.systems.object_controller import ObjectControllerParams

GAIN_SOURCES = (*CONTROLLERS, "nominal", "feas_max_decay")


NOMINAL_OMEGA, NOMINAL_ZETA = 6.0, 0.9  # rad/s, damping: poles -5.4 +- 2.6j, inside the D-region


def nominal_gain(
    omega: float = NOMINAL_OMEGA, zeta: float = NOMINAL_ZETA, geometry=None
) -> np.ndarray:
    """A reference gain that is not one of the paper's: L_c = [M omega^2, 2 zeta omega M] with M the
    object-level inertia at the design equilibrium. Under law (3) at delta = 0 the object obeys
    M x_o_ddot ~= u, so this places every pole at -zeta omega +- j omega sqrt(1 - zeta^2), inside
    the paper's D-region (Re < -0.5, |s| < 7, damping >= 0.866). Used by tests and as a baseline."""

    geometry = HandGeometry() if geometry is None else geometry
    m = object_level_terms(XO_EQ, geometry=geometry).M
    return np.hstack([m * omega**2, m * 2.0 * zeta * omega])


def gain_in_si(gain, metadata: dict | None = None) -> np.ndarray:
    """L_c in SI units; gains designed in the paper's units (mm, N mm; ``metadata["units"] ==
    "paper"``) are converted: u_p = L_p x_p with x_p = T x, u_p = S u gives L = S^-1 L_p T."""

    gain = np.asarray(gain, dtype=float)
    units = (metadata or {}).get("units", "SI")
    if units == "paper":
        return gain * PAPER_STATE_SCALE[None, :] / PAPER_INPUT_SCALE[:, None]
    if units != "SI":
        raise ValueError(f"gain units {units!r}; valid: 'SI', 'paper'")
    return gain


def controller_gain(name: str, out_dir="out", synthesis=None) -> tuple[np.ndarray, dict]:
    """(L_c in SI, description) of controller ``name``: "delta" | "feas" | "opt" from the synthesis
    (``synthesis.controllers.load_or_synthesize``: the gain file under ``out_dir/gains`` when it
    matches the current model and spec, else synthesized), or "nominal" (:func:`nominal_gain`).
    ``synthesis`` is a ``synthesis.controllers.SynthesisConfig`` (default: the paper's Sec. IV-C)."""
    if name not in GAIN_SOURCES:
        raise ValueError(f"controller={name!r}; valid: {', '.join(GAIN_SOURCES)}")
    if name == "nominal":
        return nominal_gain(), {
            "controller": "nominal",
            "omega_rad_s": NOMINAL_OMEGA,
            "zeta": NOMINAL_ZETA,
        }

    if name == "feas_max_decay":  # C^Xi_feas's scenarios, largest decay rate (not cached)
        gains = synthesize_max_decay(SynthesisConfig() if synthesis is None else synthesis)
        return gains.gain, dict(gains.metadata)
    gains = load_or_synthesize(name, out_dir, SynthesisConfig() if synthesis is None else synthesis)
    return gain_in_si(gains.gain, gains.metadata), {
        "controller": name,
        "spec_hash": gains.metadata.get("spec_hash"),
        "gamma": gains.gamma,
    }


def load_gain_file(path, name: str, synthesis=None) -> np.ndarray:
    """L_c (SI) from a gain file, which must match the current hand model and synthesis spec
    (ValueError naming both hashes otherwise)."""

    if name not in CONTROLLERS:
        raise ValueError(f"controller={name!r}; valid: {', '.join(CONTROLLERS)}")
    config = SynthesisConfig() if synthesis is None else synthesis
    expected = spec_hash(name, config, model_fingerprint(config.design_model))
    gains = load_gains(path, expected)
    return gain_in_si(gains.gain, gains.metadata)


def controller_params(gain, **changes) -> ObjectControllerParams:
    return ObjectControllerParams(gain=gain, **changes)


def gains_path(out_dir: Path | str, name: str) -> Path:
    return Path(out_dir, "gains", f"{check_controller_name(name)}.json")


def save_gains(gains: ControllerGains, out_dir: Path | str) -> Path:

    payload = {
        "name": gains.name,
        "gain": gains.gain,
        "P": gains.P,
        "Y": gains.Y,
        "gamma": gains.gamma,
        "state_scaling": gains.state_scaling,
        "metadata": gains.metadata,
    }
    return write_json(gains_path(out_dir, gains.name), payload)


def load_gains(path: Path | str, expected_hash: str | None = None) -> ControllerGains:
    """Reads a gain file; raises ValueError when it is malformed or (if ``expected_hash`` is given)
    was made for another spec or model."""
    path = Path(path)
    try:
        payload = json.loads(path.read_text())
        meta = payload["metadata"]
        gains = ControllerGains(
            name=payload["name"],
            gain=np.array(payload["gain"], dtype=float),
            P=np.array(payload["P"], dtype=float),
            Y=np.array(payload["Y"], dtype=float),
            gamma=float(payload["gamma"]),
            metadata=meta,
            state_scaling=np.array(payload["state_scaling"], dtype=float),
        )
    except (OSError, KeyError, TypeError, json.JSONDecodeError) as err:
        raise ValueError(f"gain file {path} is not a valid gain file: {err}") from err
    if gains.gain.shape != (N_INPUT, N_STATE) or not np.isfinite(gains.gain).all():
        raise ValueError(f"gain file {path}: gain has shape {gains.gain.shape}, expected (3, 6)")
    if expected_hash is not None and meta.get("spec_hash") != expected_hash:
        raise ValueError(
            f"gain file {path} was made for spec {meta.get('spec_hash')} (model "
            f"{meta.get('model_fingerprint')}), but the current spec is {expected_hash}: "
            "re-run `rdex synth` (or load_or_synthesize) to regenerate it"
        )
    return gains


def load_or_synthesize(
    controller_name: str,
    out_dir: Path | str = "out",
    config: SynthesisConfig | None = None,
    *,
    force: bool = False,
    progress: Callable[[dict], None] | None = None,
) -> ControllerGains:
    """The gains of one controller: from ``<out_dir>/gains/<name>.json`` when its spec hash matches
    the current configuration and hand model, otherwise synthesized and saved there."""
    config = SynthesisConfig() if config is None else config
    check_controller_name(controller_name)
    fingerprint = model_fingerprint(config.design_model)
    expected = spec_hash(controller_name, config, fingerprint)
    path = gains_path(out_dir, controller_name)
    if path.exists() and not force:
        try:
            return load_gains(path, expected)
        except ValueError:
            pass  # stale or foreign: regenerate below
    gains = synthesize(controller_name, config, fingerprint=fingerprint, progress=progress)
    save_gains(gains, out_dir)
    return gains
