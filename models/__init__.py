"""Model files and the one helper that makes their ``package://`` URLs resolve.

Every Parser in this project (tests, sims, Meshcat) is made by :func:`make_parser` (or, for a parser
made elsewhere, passed through :func:`configure_parser`), so ``package://robust_dexterity_models/...``
and ``package://example-robot-data/...`` resolve the same way everywhere, with no download.

Offline note: with ``DRAKE_ALLOW_NETWORK`` set to a policy that excludes ``package_map`` (CI uses
``meshcat``), Drake 1.51's pip wheel cannot construct any ``Parser``: its default package map declares
the remote ``drake_models`` package, and that declaration fails fast when downloads are forbidden and
the package is not in Drake's download cache. :func:`make_parser` therefore gives Drake, for this
process only, a private cache in which ``drake_models`` is an empty placeholder. Nothing is
downloaded; a ``package://drake_models/...`` URL then fails with "file not found", which is the
policy's intent. Our models never use ``drake_models``.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import re
import tempfile
from pathlib import Path

import pydrake
from pydrake.multibody.parsing import Parser

MODELS_DIR = Path(__file__).resolve().parent
PACKAGE_NAME = "robust_dexterity_models"
EXAMPLE_ROBOT_DATA = "example-robot-data"


def example_robot_data_dir() -> Path:
    """The share folder of the ``example-robot-data`` pip package (Baxter's URDF and meshes).

    Its URDFs say ``package://example-robot-data`` while its package.xml names another package,
    so the path is registered by hand in :func:`configure_parser`.
    """
    try:
        dist = importlib.metadata.distribution(EXAMPLE_ROBOT_DATA)
    except importlib.metadata.PackageNotFoundError as err:
        raise RuntimeError(
            "the 'example-robot-data' package is not installed; it is a declared dependency: "
            "run `pip install -e .` (or `make test`) in the project"
        ) from err
    share = Path(dist.locate_file("cmeel.prefix/share/example-robot-data"))
    if not (share / "robots").is_dir():
        raise RuntimeError(f"example-robot-data is installed but has no robots/ folder at {share}")
    return share


def _downloads_forbidden() -> bool:
    policy = os.environ.get("DRAKE_ALLOW_NETWORK")
    if policy is None:
        return False
    allowed = {part.strip() for part in policy.split(":")}
    return "package_map" not in allowed


def _use_offline_drake_models_placeholder() -> None:
    """See the module docstring: lets Drake declare ``drake_models`` without fetching it."""
    if not _downloads_forbidden() or os.environ.get("TEST_TMPDIR"):
        # Downloads allowed (Drake fetches lazily, only on use), or a cache is already chosen.
        return

    spec_file = Path(pydrake.__file__).parent / "share/drake/multibody/parsing/drake_models.json"
    spec = json.loads(spec_file.read_text())
    strip_prefix_hash = hashlib.sha256(spec.get("strip_prefix", "").encode()).hexdigest()
    root = Path(tempfile.gettempdir()) / f"rdex-drake-offline-{os.getuid()}"
    placeholder = (
        root / ".cache" / "drake" / "package_map" / f"{spec['sha256']}-{strip_prefix_hash}"
    )
    placeholder.mkdir(parents=True, exist_ok=True)
    (placeholder / "package.xml").write_text(
        '<?xml version="1.0"?><package format="2"><name>drake_models</name><version>0</version>'
        "<description>empty offline placeholder (DRAKE_ALLOW_NETWORK forbids downloads)"
        "</description><maintainer email='none@invalid'>none</maintainer><license>none</license>"
        "</package>\n"
    )
    # Drake looks for its cache in ${TEST_TMPDIR}/.cache first (find_cache.cc).
    os.environ["TEST_TMPDIR"] = str(root)


def make_parser(plant_or_builder, model_name_prefix: str | None = None) -> Parser:
    """A ``Parser`` for ``plant_or_builder`` (a MultibodyPlant or a DiagramBuilder holding one) with
    our packages registered; works offline under ``DRAKE_ALLOW_NETWORK``."""
    _use_offline_drake_models_placeholder()
    if model_name_prefix is None:
        parser = Parser(plant_or_builder)
    else:
        parser = Parser(plant_or_builder, model_name_prefix)
    return configure_parser(parser)


def configure_parser(parser: Parser) -> Parser:
    """Registers this project's model packages with ``parser`` and returns it."""
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.Add(PACKAGE_NAME, str(MODELS_DIR))
    if not package_map.Contains(EXAMPLE_ROBOT_DATA):
        package_map.Add(EXAMPLE_ROBOT_DATA, str(example_robot_data_dir()))
    return parser


def _model_file(relative_path: str) -> Path:
    """The file ``relative_path`` below ``models/``; an error naming it if there is none."""
    path = MODELS_DIR / relative_path
    if not path.is_file():
        raise FileNotFoundError(f"no model file {relative_path!r} under models/")
    return path


def package_url(relative_path: str) -> str:
    """``package://`` URL of a file below ``models/``."""
    _model_file(relative_path)
    return f"package://{PACKAGE_NAME}/{relative_path}"


# A <uri> that is not a package:// URL: resolved against the file's folder, which a string has not.
_RELATIVE_URI = re.compile(r"<uri>\s*(?!package://)")


def add_package_sdf(parser: Parser, relative_path: str) -> list:
    """Adds the models of the SDF file ``relative_path`` below ``models/`` to ``parser``'s plant;
    returns their model instances.

    The file is parsed from its text: libsdformat rebuilds its schema (``sdf::init``) for every
    file it reads, about 40 ms here, while the same text as a string parses in 0.5 ms into the
    same plant. A string has no folder to resolve relative URIs against, so an SDF with one is
    refused."""
    text = _model_file(relative_path).read_text()
    if _RELATIVE_URI.search(text):
        raise ValueError(
            f"{relative_path} has a <uri> that is not a package:// URL; add_package_sdf parses the "
            "text without the file's folder, so use package:// URLs in model files"
        )
    return parser.AddModelsFromString(text, "sdf")
