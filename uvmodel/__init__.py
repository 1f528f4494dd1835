"""uvmodel: UV-map hand-object reconstruction with latent grasp optimisation (torch)."""

from graspeval import __version__  # one distribution, one version

__all__ = ["__version__"]
