"""Locations of the bundled assets and of the user's optional MANO folder.

The assets are found, in this order: the folder named by ``UVGRASP_ASSETS_DIR``; the ``assets/``
folder of the source tree when the code runs from a checkout (``pyproject.toml`` and
``assets/hands`` beside the package); else the installed package ``uvgrasp_assets``, which is the
same folder as shipped in the wheel (hands and objects only; see setup.py).
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

__all__ = ["REPO_ROOT", "IN_CHECKOUT", "ASSETS_DIR", "HANDS_DIR", "OBJECTS_DIR", "MODELS_DIR", "mano_dir_from_env"]

ASSETS_PACKAGE = "uvgrasp_assets"  # the import name setup.py gives to assets/ in the wheel

REPO_ROOT = Path(__file__).resolve().parent.parent
IN_CHECKOUT = (REPO_ROOT / "pyproject.toml").is_file() and (REPO_ROOT / "assets" / "hands").is_dir()


def _bundled_assets_dir() -> Path:
    """The checkout's assets/, else the installed ``uvgrasp_assets`` folder, else the checkout path.

    The last case (a broken install) is left for the loaders to report: the hand loader names the
    missing file and the object library says it is empty, each as a one-line error.
    """
    if IN_CHECKOUT:
        return REPO_ROOT / "assets"
    try:
        installed = importlib.resources.files(ASSETS_PACKAGE)
    except ModuleNotFoundError:
        return REPO_ROOT / "assets"
    return Path(str(installed))


ASSETS_DIR = Path(os.environ["UVGRASP_ASSETS_DIR"]) if os.environ.get("UVGRASP_ASSETS_DIR") \
    else _bundled_assets_dir()
HANDS_DIR = ASSETS_DIR / "hands"
OBJECTS_DIR = ASSETS_DIR / "objects"
MODELS_DIR = ASSETS_DIR / "models"  # committed checkpoints: in a checkout only (the wheel leaves them out)


def mano_dir_from_env() -> Path | None:
    """The MANO folder named by ``UVGRASP_MANO_DIR``, or None when unset."""
    value = os.environ.get("UVGRASP_MANO_DIR")
    return Path(value) if value else None
