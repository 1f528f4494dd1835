"""What goes into the wheel beyond pyproject.toml: the two code packages and the run-time assets.

``assets/`` stays at the top of the source tree (scripts, tests and `make demo` read it there) and is
installed as the package ``uvgrasp_assets`` (graspeval.paths finds it with importlib.resources). Only
what the code reads at run time is shipped: the hand models and the object library with its convex
decompositions, textures and licence notes; not the demo split, the reports, the build scripts or the
trained checkpoints (assets/models, 25 MB: a checkout's; graspeval users should not carry them), only the
notes on them that `uvmodel benchmark` quotes in its table (assets/models/table_notes.md).
"""

from setuptools import find_packages, setup

ASSET_FILES = [
    "README.md",
    "hands/README.md", "hands/*.npz", "hands/*.png",
    "objects/README.md", "objects/*/meta.json", "objects/*/mesh.npz", "objects/*/texture.jpg",
    "objects/*/convex.npz", "objects/*/convex.json",
    "models/table_notes.md",
]

setup(
    packages=find_packages(include=["graspeval", "graspeval.*", "uvmodel", "uvmodel.*"]) + ["uvgrasp_assets"],
    package_dir={"uvgrasp_assets": "assets"},
    package_data={"uvgrasp_assets": ASSET_FILES},
    include_package_data=False,  # exactly the files above, whatever else lies in the folders
)
