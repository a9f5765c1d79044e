"""Where a hand controller's gain comes from: the gain files of the scenario syntheses (one per
controller under ``<out>/gains``, reused while their spec hash matches) and the nominal reference
gain, converted to SI for ``ObjectControllerParams``."""

from __future__ import annotations

import dataclasses
import json
import sys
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
    scenarios_for,
    spec_hash,
    synthesize,
    synthesize_max_decay,
)
from robust_dexterity.synthesis.dregion import DRegion, lmi_max_eigenvalues
from robust_dexterity.synthesis.hand_dynamics import object_level_terms
from robust_dexterity.synthesis.scenarios import (
    DELTA_GRID_SIZE,
    PAPER_INPUT_SCALE,
    PAPER_STATE_SCALE,
)
from robust_dexterity.systems.object_controller import ObjectControllerParams

# C^Xi_feas's scenarios with the largest decay rate one gain allows (synthesize_max_decay), cached
# like the three designs; its spec hash covers the bisection's steps too.
MAX_DECAY = "feas_max_decay"
MAX_DECAY_STEPS = 6
GAIN_SOURCES = (*CONTROLLERS, "nominal", MAX_DECAY)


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
    """(L_c in SI, description) of controller ``name``: "delta" | "feas" | "opt" | "feas_max_decay"
    from the synthesis (:func:`load_or_synthesize`: the gain file under ``out_dir/gains`` when it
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

    gains = load_or_synthesize(name, out_dir, SynthesisConfig() if synthesis is None else synthesis)
    if name == MAX_DECAY:
        return gains.gain, {k: v for k, v in gains.metadata.items() if k != "cache"}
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
    check_gains(gains, config, path)
    return gain_in_si(gains.gain, gains.metadata)


def controller_params(gain, **changes) -> ObjectControllerParams:
    return ObjectControllerParams(gain=gain, **changes)


# ---- the gain-file cache ------------------------------------------------------------------------
# One file per (controller, spec): the default spec keeps the readable path gains/<name>.json, any
# other spec gets gains/<name>-<spec_hash>.json, so a custom synthesis is never overwritten by a
# default one in the same --out. Files are written atomically and checked before use.

LMI_TOLERANCE = 1e-6  # largest LMI eigenvalue may exceed gamma by this much (rounding)
PROBE_SCENARIOS = 256  # Xi controllers: the first scenarios of their recorded seed are re-checked


def _check_cached_name(name: str) -> str:
    return name if name == MAX_DECAY else check_controller_name(name)


def cache_hash(name: str, config: SynthesisConfig, fingerprint: str) -> str:
    """The spec hash a gain file of ``name`` must carry (the max-decay design's includes its
    bisection steps)."""
    if name == MAX_DECAY:
        return spec_hash(f"{name}(steps={MAX_DECAY_STEPS})", config, fingerprint)
    return spec_hash(name, config, fingerprint)


def gains_path(out_dir: Path | str, name: str, config: SynthesisConfig | None = None) -> Path:
    """``<out_dir>/gains/<name>.json`` for the default spec, ``<name>-<spec_hash>.json`` for any
    other ``config``."""
    _check_cached_name(name)
    if config is None or config == SynthesisConfig():
        return Path(out_dir, "gains", f"{name}.json")
    return Path(out_dir, "gains", f"{name}-{cache_hash(name, config, model_fingerprint())}.json")


def save_gains(
    gains: ControllerGains,
    out_dir: Path | str,
    config: SynthesisConfig | None = None,
    *,
    name: str | None = None,
) -> Path:
    """Writes the gain file of ``gains`` (atomically) where :func:`gains_path` puts ``config``
    for ``name`` (default ``gains.name``; the max-decay design's gains are named "feas", the
    family of their scenarios)."""
    payload = {
        "name": gains.name,
        "gain": gains.gain,
        "P": gains.P,
        "Y": gains.Y,
        "gamma": gains.gamma,
        "state_scaling": gains.state_scaling,
        "metadata": {k: v for k, v in gains.metadata.items() if k != "cache"},
    }
    path = gains_path(out_dir, gains.name if name is None else name, config)
    return write_json(path, payload)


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
    except (OSError, KeyError, TypeError, ValueError, AttributeError) as err:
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


def check_gains(gains: ControllerGains, config: SynthesisConfig, path: Path | str = "") -> None:
    """A gain file is used only if it is what its synthesis produced: L_c = Y P^-1 (in the
    balanced coordinates, then unscaled) and P, Y satisfy the LMIs of its region, lambda_max <=
    gamma, on the scenarios it was made for (C^Delta: the whole Delta grid; C^Xi: the first
    PROBE_SCENARIOS draws of its recorded seed, a subset of its N). ValueError otherwise: a
    gain edited by hand with the hash left intact is refused."""
    where = f"gain file {path}" if path else f"gains {gains.name}"
    P, Y, t = gains.P, gains.Y, gains.state_scaling
    if P.shape != (N_STATE, N_STATE) or Y.shape != (N_INPUT, N_STATE) or t.shape != (N_STATE,):
        raise ValueError(
            f"{where}: P {P.shape}, Y {Y.shape}, state_scaling {t.shape}; expected (6, 6), "
            "(3, 6), (6,)"
        )
    if not (np.isfinite(P).all() and np.isfinite(Y).all() and np.all(t > 0)):
        raise ValueError(f"{where}: P, Y or state_scaling is not finite and positive")
    try:
        expected = np.linalg.solve(P.T, Y.T).T / t[None, :]
    except np.linalg.LinAlgError as err:
        raise ValueError(f"{where}: P is singular ({err})") from None
    scale = max(1.0, float(np.abs(expected).max()))
    deviation = float(np.abs(gains.gain - expected).max())
    if not deviation <= 1e-8 * scale:
        raise ValueError(
            f"{where}: the stored gain differs from Y P^-1 by {deviation:.3g} (edited by hand?)"
        )
    n = int(gains.metadata.get("N", PROBE_SCENARIOS))
    n = DELTA_GRID_SIZE if gains.name == "delta" else max(1, min(n, PROBE_SCENARIOS))
    batch = scenarios_for(gains.name, config, n)
    A_hat, B_hat = gains.balanced(batch.A, batch.B)
    worst = float(lmi_max_eigenvalues(A_hat, B_hat, P, Y, config.region).max())
    if not worst <= gains.gamma + LMI_TOLERANCE:
        raise ValueError(
            f"{where}: P, Y break their LMIs on the {n} scenarios they were made for (largest "
            f"eigenvalue {worst:.4g} > gamma {gains.gamma:.4g})"
        )


def _checked_spec(name: str, config: SynthesisConfig, gains, path) -> SynthesisConfig:
    """The spec whose LMIs a cached gain must satisfy: ``config``, with the max-decay design's
    region at the decay rate it reached."""
    if name != MAX_DECAY:
        return config
    try:
        region = DRegion(**gains.metadata["region"])
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"gain file {path} has no valid reached region: {err}") from None
    return dataclasses.replace(config, region=region)


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def load_or_synthesize(
    controller_name: str,
    out_dir: Path | str = "out",
    config: SynthesisConfig | None = None,
    *,
    force: bool = False,
    progress: Callable[[dict], None] | None = None,
    log: Callable[[str], None] | None = _say,
    workers: int = 1,
) -> ControllerGains:
    """The gains of one controller: from :func:`gains_path` when its spec hash matches the current
    configuration and hand model and :func:`check_gains` accepts it, otherwise synthesized and
    saved there. ``log`` (stderr by default, None: silent) is told which of the three happened;
    ``metadata["cache"]`` says it too (``status``: reused | synthesized | regenerated, ``file``,
    ``reason``), and is not written to the file. ``workers``: processes for sampling Xi.
    ``controller_name`` "feas_max_decay": :func:`synthesize_max_decay`'s gains, checked in the
    region they reached."""
    config = SynthesisConfig() if config is None else config
    _check_cached_name(controller_name)
    fingerprint = model_fingerprint(config.design_model)
    expected = cache_hash(controller_name, config, fingerprint)
    path = gains_path(out_dir, controller_name, config)
    reason = None
    if force:
        reason = "--force" if path.exists() else None
    elif path.exists():
        try:
            gains = load_gains(path, expected)
            check_gains(gains, _checked_spec(controller_name, config, gains, path), path)
        except ValueError as err:
            stale = "was made for spec" in str(err)
            reason = ("stale spec: " if stale else "rejected: ") + str(err)
        else:
            gains.metadata["cache"] = {"status": "reused", "file": str(path), "reason": None}
            if log is not None:
                log(f"gains {controller_name}: reused {path}")
            return gains
    if controller_name == MAX_DECAY:
        gains = synthesize_max_decay(config, steps=MAX_DECAY_STEPS)
        gains.metadata.update(spec_hash=expected, model_fingerprint=fingerprint)
    else:
        gains = synthesize(
            controller_name, config, fingerprint=fingerprint, progress=progress, workers=workers
        )
    save_gains(gains, out_dir, config, name=controller_name)
    status = "synthesized" if reason is None else "regenerated"
    gains.metadata["cache"] = {"status": status, "file": str(path), "reason": reason}
    if log is not None:
        log(
            f"gains {controller_name}: {status} {path}" + ("" if reason is None else f" ({reason})")
        )
    return gains
