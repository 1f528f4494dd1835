"""`graspeval import` and `graspeval export`: real datasets and leaderboard submissions to and from schema v1."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable, Optional

import typer

__all__ = ["register"]

IMPORT_FORMATS_HELP = ("freihand | ho3d | dexycb (a dataset split) or freihand-pred | ho3d-pred (a pred.json) | "
                       "dexycb-pred (an HPE results file)")


def register(app: typer.Typer, fail: Callable[[list[str] | str], None], console) -> None:
    """Add the ``import`` and ``export`` commands to ``app``; ``fail`` prints a user's mistake and exits 2."""

    @app.command("import")
    def import_cmd(fmt: str = typer.Argument(..., metavar="FORMAT", help=IMPORT_FORMATS_HELP),
                   source: Path = typer.Argument(..., help="Dataset root folder, or the submission pred.json."),
                   out: Path = typer.Option(..., "--out", help="Schema v1 file to write (.npz)."),
                   split: Optional[str] = typer.Option(None, "--split", help="freihand: training | evaluation; ho3d: train; dexycb: s0-train ... s3-test (s0-s3 x train, val, test)."),
                   gt: Optional[Path] = typer.Option(None, "--gt", help="freihand-pred / ho3d-pred: the imported ground truth whose sample order the submission follows."),
                   mano_dir: Optional[Path] = typer.Option(None, "--mano-dir", help="The user's MANO folder: hand vertices for HO3D / DexYCB (joints only without it)."),
                   objects: Optional[Path] = typer.Option(None, "--objects", help="Models folder of the dataset's poses, checked to hold <id>/textured_simple.obj (DexYCB default: ROOT/models)."),
                   side: Optional[str] = typer.Option(None, "--side", help="dexycb: right | left (needed with --mano-dir); default both (joints only)."),
                   root: Optional[Path] = typer.Option(None, "--root", help="dexycb-pred: the DexYCB folder (the results' image ids count the split's frames).")) -> None:
        """Write a dataset split as ground truth, or a leaderboard submission as predictions (schema v1)."""
        from graspeval.io.datasets import DATASETS, SUBMISSION_FORMATS, DatasetError, import_dataset, import_submission
        from graspeval.io.schema import SchemaError

        try:
            if fmt in SUBMISSION_FORMATS:
                if gt is None:
                    fail(f"{fmt}: --gt GT.npz is required (the submission's entries follow the ground truth's order)")
                done = import_submission(fmt, source, gt, out, root)
                console.print(f"{out}: {done['n_samples']} predictions from {done['n_entries']} entries of {source}"
                              + (" (objects from the ground truth)" if done["objects_from_gt"] else ""), highlight=False)
                return
            if fmt not in DATASETS:
                fail(f"FORMAT: expected one of {', '.join(DATASETS + SUBMISSION_FORMATS)}, got {fmt!r}")
            if split is None:
                fail(f"{fmt}: --split NAME is required")
            doc = import_dataset(fmt, source, split, out, mano_dir=mano_dir, objects_dir=objects, side=side,
                                 command=["graspeval", *sys.argv[1:]])
        except SchemaError as err:
            fail([str(p) for p in err.problems])
        except (DatasetError, ValueError, FileNotFoundError) as err:
            fail(str(err))
        console.print(f"{out}: {doc['n_samples']} samples, {doc['kind']} ({doc['n_skipped']} frames skipped); "
                      f"evaluate with:\n  {doc['evaluate']}", highlight=False)

    @app.command("export")
    def export_cmd(fmt: str = typer.Argument(..., metavar="FORMAT", help="freihand | ho3d | dexycb"),
                   pred: Path = typer.Argument(..., help="Prediction file (schema v1 .npz)."),
                   out: Path = typer.Option(..., "--out", help="The leaderboard's pred.json to write."),
                   order: Optional[Path] = typer.Option(None, "--order", help="ho3d: its evaluation.txt (the server's order); default the file's order."),
                   mano_dir: Optional[Path] = typer.Option(None, "--mano-dir", help="Regress missing joints with the user's MANO (mano-* files)."),
                   root: Optional[Path] = typer.Option(None, "--root", help="dexycb: the DexYCB folder (the results' image ids count the split's frames).")) -> None:
        """Write predictions in a leaderboard's submission format (FreiHAND or HO3D pred.json, DexYCB HPE results)."""
        from graspeval.io.datasets import DatasetError, export_submission
        from graspeval.io.schema import SchemaError

        try:
            done = export_submission(fmt, pred, out, order, mano_dir, root)
        except SchemaError as err:
            fail([str(p) for p in err.problems])
        except (DatasetError, ValueError, FileNotFoundError) as err:
            fail(str(err))
        if fmt == "dexycb":
            console.print(f"{out}: {done['n_samples']} samples of {done['split']} (HPE results, joints in mm)",
                          highlight=False)
            return
        console.print(f"{out}: {done['n_samples']} samples ({done['n_verts']} vertices each)", highlight=False)
