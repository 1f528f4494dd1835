"""The `uvmodel` command line: the root app, its commands (from the cli_* modules) and the console entry point."""

from __future__ import annotations

import sys

import typer

from uvmodel import __version__
from uvmodel.cli_common import USAGE_ERROR
from uvmodel.cli_data import bank, demo_split, gallery, grasp_quality, hand, subset, synth
from uvmodel.cli_infer import benchmark, fit, predict, refine, sweep
from uvmodel.cli_train import train_app

__all__ = ["app", "main"]

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="uvmodel: UV-based hand-object reconstruction with grasp optimisation.")


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"uvmodel {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """uvmodel: UV-based hand-object reconstruction with grasp optimisation."""


# The commands in the order `uvmodel --help` lists them (the train group comes after the commands).
for _name, _command in (("hand", hand), ("gallery", gallery), ("grasp-quality", grasp_quality), ("bank", bank), ("synth", synth),
                        ("demo-split", demo_split), ("subset", subset), ("refine", refine), ("sweep", sweep), ("fit", fit),
                        ("predict", predict), ("benchmark", benchmark)):
    app.command(_name)(_command)
app.add_typer(train_app, name="train")


TORCH_MODULES = ("torch", "torchvision", "kornia")  # what the [torch] extra adds
# uvgrasp is not on the registry yet: name what installs from a checkout (README, "Install")
ERR_NO_TORCH = ("error: this uvmodel command needs {module}, which is not installed: pip install '.[torch]' from a "
                "checkout (or pip install torch==2.14.1 torchvision==0.29.1 kornia)")


def main() -> None:
    """Entry point of the ``uvmodel`` console script.

    The commands import torch when they run (``--help`` and ``--version`` do not), so a plain
    ``pip install uvgrasp`` gets one line naming the extra and exit status 2 instead of a traceback.
    """
    try:
        app()
    except ModuleNotFoundError as exc:
        module = (exc.name or "").split(".")[0]
        if module not in TORCH_MODULES:
            raise
        print(ERR_NO_TORCH.format(module=module), file=sys.stderr)
        sys.exit(USAGE_ERROR)
