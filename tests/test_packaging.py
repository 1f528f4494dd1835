"""The project as a user gets it: sdist -> wheel -> a fresh virtualenv, run from a folder outside the checkout.

No network: the wheel is built without build isolation, installed with ``--no-deps --no-index``, and
the new environment sees the dependencies already installed here through a folder of symbolic links
named in a .pth file. That folder leaves out torch (and what only torch needs), this project's own
editable install and every .pth hook, so the wheel is all of uvgrasp the new environment can import,
and `uvmodel` meets an environment without torch, as after a plain ``pip install uvgrasp``.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import site
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

import graspeval
from graspeval.assets.hands import load_hand_model
from graspeval.assets.objects import ObjectLibrary
from graspeval.io import write_hand_set

REPO = Path(graspeval.__file__).resolve().parent.parent
VERSION = graspeval.__version__
# Left out of the new environment: torch and its companions, and this project as installed here.
HIDDEN = re.compile(r"^(torch|functorch|kornia|triton|nvidia|uvgrasp|graspeval|uvmodel|__editable__)", re.I)
OBJECT_ID = "061_foam_brick"
TIMEOUT = 300


def _clean_env() -> dict[str, str]:
    """This process's environment without what points Python at the checkout or changes uvgrasp."""
    return {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "UVGRASP_", "VIRTUAL_ENV", "PYTEST"))}


def _run(cmd: list, cwd: Path, env: dict | None = None, check: bool = True) -> subprocess.CompletedProcess:
    out = subprocess.run([str(c) for c in cmd], cwd=cwd, env=_clean_env() if env is None else env,
                         capture_output=True, text=True, timeout=TIMEOUT)
    if check and out.returncode != 0:
        raise AssertionError(f"{cmd} exited {out.returncode}\n{out.stdout}\n{out.stderr}")
    return out


def _dependency_farm(farm: Path) -> None:
    """Symbolic links to every entry of this interpreter's site-packages except the hidden ones."""
    farm.mkdir()
    dirs = [*site.getsitepackages(), *([site.getusersitepackages()] if site.ENABLE_USER_SITE else [])]
    for d in map(Path, dict.fromkeys(dirs)):
        if not d.is_dir():
            continue
        for entry in sorted(d.iterdir()):
            if HIDDEN.match(entry.name) or entry.suffix == ".pth" or entry.name == "__pycache__":
                continue
            if not (farm / entry.name).exists():
                (farm / entry.name).symlink_to(entry)


def _fresh_clone(dst: Path) -> Path:
    """The checkout's files as a clone of the working tree would hold them (tracked or not ignored).

    Building there leaves nothing in the checkout (setuptools writes uvgrasp.egg-info beside
    pyproject.toml, and reuses a stale one's file list) and lets parallel test workers build at once.
    """
    listed = _run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO, check=False)
    if listed.returncode != 0:
        pytest.skip(f"the checkout is not a git work tree: {listed.stderr.strip()}")
    for rel in filter(None, listed.stdout.split("\0")):
        src = REPO / rel
        if src.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)
    return dst


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(sdist, wheel): the sdist from a fresh clone, the wheel from the sdist (as `python -m build` does)."""
    clone = _fresh_clone(tmp_path_factory.mktemp("clone"))
    dist = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-c", "import sys; from setuptools import build_meta; build_meta.build_sdist(sys.argv[1])",
          dist], cwd=clone)
    sdist = dist / f"uvgrasp-{VERSION}.tar.gz"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-cache-dir", "-q",
          "-w", dist, sdist], cwd=dist)
    return sdist, dist / f"uvgrasp-{VERSION}-py3-none-any.whl"


@pytest.fixture(scope="module")
def venv(built, tmp_path_factory):
    """A fresh virtualenv holding the wheel; returns (bin dir, site-packages, environment variables)."""
    root = tmp_path_factory.mktemp("venv")
    env_dir = root / "env"
    _run([sys.executable, "-m", "venv", "--without-pip", env_dir], cwd=root)
    python = env_dir / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "--no-cache-dir",
          "-q", built[1]], cwd=root)
    purelib = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                        cwd=root).stdout.strip())
    _dependency_farm(root / "deps")
    (purelib / "zz_uvgrasp_test_deps.pth").write_text(f"{root / 'deps'}\n")
    env = _clean_env()
    env.update(PATH=f"{env_dir / 'bin'}{os.pathsep}{env.get('PATH', '')}", PYTHONNOUSERSITE="1",
               UVGRASP_CACHE_DIR=str(root / "cache"), HOME=str(root / "home"))
    return env_dir / "bin", purelib, env


@pytest.fixture()
def outside(tmp_path):
    """A working folder outside the checkout."""
    assert REPO not in tmp_path.resolve().parents
    return tmp_path


def _sample_file(path: Path) -> Path:
    """Three open hands (the template, no pose) around the foam brick 0.5 m in front of the camera:
    hand centred on the object, 8 cm and 30 cm beside it (deep, shallow and no contact)."""
    template = load_hand_model("openhand-right").v_template
    obj = ObjectLibrary().get(OBJECT_ID)
    pose = np.eye(4)
    pose[:3, 3] = (0.0, 0.0, 0.5)
    centre = obj.vertices.mean(axis=0) + pose[:3, 3]
    verts = [template - template.mean(axis=0) + centre + (dx, 0.0, 0.0) for dx in (0.0, 0.08, 0.3)]
    write_hand_set(path, sample_id=np.array(["deep", "near", "far"]), hand_verts=np.asarray(verts, np.float32),
                   hand_model="openhand-right", object_id=np.array([OBJECT_ID] * 3),
                   object_pose=np.repeat(pose[None].astype(np.float32), 3, axis=0))
    return path


def _rows(csv_path: Path) -> dict[str, dict[str, str]]:
    with open(csv_path, newline="") as f:
        return {row["sample_id"]: row for row in csv.DictReader(f)}


@pytest.mark.slow
def test_sdist_and_wheel_carry_the_code_and_runtime_assets_only(built):
    sdist, wheel = built
    with tarfile.open(sdist) as tar:
        in_sdist = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    with zipfile.ZipFile(wheel) as zf:
        in_wheel = set(zf.namelist())
        meta = zf.read(f"uvgrasp-{VERSION}.dist-info/METADATA").decode()
        scripts = zf.read(f"uvgrasp-{VERSION}.dist-info/entry_points.txt").decode()

    shipped = sorted(str(p.relative_to(REPO / "assets")) for sub in ("hands", "objects")
                     for p in (REPO / "assets" / sub).rglob("*") if p.is_file() and not p.name.startswith("."))
    assert len(shipped) > 80 and "objects/006_mustard_bottle/convex.npz" in shipped
    for name in shipped + ["README.md"]:
        assert f"uvgrasp_assets/{name}" in in_wheel, name
        assert f"assets/{name}" in in_sdist, name
    code = [str(p.relative_to(REPO)) for pkg in ("graspeval", "uvmodel") for p in (REPO / pkg).rglob("*.py")]
    assert code and set(code) <= in_wheel and set(code) <= in_sdist
    for names in (in_wheel, in_sdist):
        assert not [n for n in names if re.match(r"(uvgrasp_assets|assets)/demo|reports/|scripts/|tests/", n)]
    assert {"LICENSE", "pyproject.toml", "setup.py", "README.md"} <= in_sdist
    assert f"uvgrasp-{VERSION}.dist-info/licenses/LICENSE" in in_wheel

    assert re.search(r"^License-Expression: MIT( AND [\w.-]+)*$", meta, re.M)
    assert not re.search(r"^License: ", meta, re.M) and "Classifier: License ::" not in meta
    assert f"Version: {VERSION}" in meta and "Requires-Python: >=3.10" in meta
    assert "Classifier: Programming Language :: Python :: 3.11" in meta
    requires = re.findall(r"^Requires-Dist: (.*)$", meta, re.M)
    assert not [r for r in requires if re.match(r"(torch|torchvision|kornia)\b", r) and "extra ==" not in r]
    for pin in ("torch==2.14.1", "torchvision==0.29.1", "kornia>=0.7"):
        assert f'{pin}; extra == "torch"' in requires
    assert "pyyaml>=6.0" in requires  # the DexYCB reader imports yaml
    assert "graspeval = graspeval.cli:main" in scripts and "uvmodel = uvmodel.cli:main" in scripts


@pytest.mark.slow
def test_installed_wheel_evaluates_from_any_folder(venv, outside):
    bin_dir, purelib, env = venv
    python = bin_dir / "python"
    probe = ("import json, sys, graspeval, graspeval.paths as p, importlib.util as u; "
             "print(json.dumps([graspeval.__file__, str(p.ASSETS_DIR), sys.path, u.find_spec('torch') is None]))")
    assert "No broken requirements" in _run([python, "-m", "pip", "check"], outside, env).stdout
    module_file, assets_dir, sys_path, no_torch = json.loads(_run([python, "-c", probe], outside, env).stdout)
    assert Path(module_file).is_relative_to(purelib) and Path(assets_dir) == purelib / "uvgrasp_assets"
    assert no_torch and not [e for e in sys_path if e and Path(e).resolve() == REPO]
    assert _run([bin_dir / "graspeval", "--version"], outside, env).stdout.strip() == f"graspeval {VERSION}"
    assert _run([python, "-m", "graspeval", "--version"], outside, env).stdout.strip() == f"graspeval {VERSION}"

    listed = json.loads(_run([bin_dir / "graspeval", "objects", "--json"], outside, env).stdout)
    assert listed == ObjectLibrary().summary_rows()  # every object with its committed decomposition

    pred = _sample_file(outside / "pred.npz")
    valid = _run([bin_dir / "graspeval", "validate", "pred.npz"], outside, env)
    assert "valid, 3 samples" in valid.stdout
    _run([bin_dir / "graspeval", "evaluate", "pred.npz", "--out", "run", "--no-sim", "--no-progress"], outside, env)
    # the same command from the checkout gives the same numbers
    checkout_env = {**env, "PATH": os.environ["PATH"], "PYTHONPATH": str(REPO)}
    _run([sys.executable, "-m", "graspeval", "evaluate", pred, "--out", outside / "ref", "--no-sim", "--no-progress"],
         outside, checkout_env)
    got, want = _rows(outside / "run" / "per_sample.csv"), _rows(outside / "ref" / "per_sample.csv")
    assert set(got) == {"deep", "near", "far"} and got == want
    assert float(got["deep"]["pd_mm"]) > float(got["near"]["pd_mm"]) > 1.0
    assert float(got["far"]["pd_mm"]) == 0.0 and got["far"]["in_contact"] == "False"


@pytest.mark.slow
def test_assets_dir_override_and_empty_library_in_the_installed_wheel(venv, outside):
    bin_dir, _, env = venv
    one = outside / "assets" / "objects" / OBJECT_ID
    one.mkdir(parents=True)
    for f in (REPO / "assets" / "objects" / OBJECT_ID).iterdir():
        (one / f.name).write_bytes(f.read_bytes())
    listed = json.loads(_run([bin_dir / "graspeval", "objects", "--json"], outside,
                             {**env, "UVGRASP_ASSETS_DIR": str(outside / "assets")}).stdout)
    assert [r["id"] for r in listed] == [OBJECT_ID]

    (outside / "empty").mkdir()
    out = _run([bin_dir / "graspeval", "objects"], outside, {**env, "UVGRASP_ASSETS_DIR": str(outside / "empty")},
               check=False)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "object library is empty" in out.stderr


@pytest.mark.slow
def test_uvmodel_without_torch_says_what_to_install(venv, outside):
    bin_dir, _, env = venv
    assert _run([bin_dir / "uvmodel", "--version"], outside, env).stdout.strip() == f"uvmodel {VERSION}"
    assert "hand" in _run([bin_dir / "python", "-m", "uvmodel", "--help"], outside, env).stdout
    out = _run([bin_dir / "uvmodel", "hand", "--out", "hand.ply"], outside, env, check=False)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.strip().splitlines() == [
        "error: this uvmodel command needs torch, which is not installed: pip install '.[torch]' from a checkout "
        "(or pip install torch==2.14.1 torchvision==0.29.1 kornia)"]
    assert not (outside / "hand.ply").exists()


@pytest.mark.parametrize("missing", ["torch", "torch._C", "torchvision", "kornia"])
def test_uvmodel_main_turns_a_missing_torch_into_one_line(monkeypatch, capsys, missing):
    import uvmodel.cli as cli

    def command() -> None:
        raise ModuleNotFoundError(f"No module named {missing!r}", name=missing)

    monkeypatch.setattr(cli, "app", command)
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.splitlines() == [cli.ERR_NO_TORCH.format(module=missing.split(".")[0])]


def test_uvmodel_main_leaves_other_missing_modules_alone(monkeypatch):
    import uvmodel.cli as cli

    def command() -> None:
        raise ModuleNotFoundError("No module named 'torchmetrics'", name="torchmetrics")

    monkeypatch.setattr(cli, "app", command)
    with pytest.raises(ModuleNotFoundError, match="torchmetrics"):
        cli.main()
