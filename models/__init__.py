"""Model files and the one helper that makes their ``package://`` URLs resolve.

Every Parser in this project (tests, sims, Meshcat) goes through :func:`configure_parser`, so
``package://robust_dexterity_models/...`` and ``package://example-robot-data/...`` resolve the same
way everywhere, with no download.
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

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


def configure_parser(parser: Parser) -> Parser:
    """Registers this project's model packages with ``parser`` and returns it."""
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.Add(PACKAGE_NAME, str(MODELS_DIR))
    if not package_map.Contains(EXAMPLE_ROBOT_DATA):
        package_map.Add(EXAMPLE_ROBOT_DATA, str(example_robot_data_dir()))
    return parser


def package_url(relative_path: str) -> str:
    """``package://`` URL of a file below ``models/``."""
    if not (MODELS_DIR / relative_path).is_file():
        raise FileNotFoundError(f"no model file {relative_path!r} under models/")
    return f"package://{PACKAGE_NAME}/{relative_path}"
