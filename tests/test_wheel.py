"""tinav as a library: the wheel, installed into a fresh environment and run outside any checkout (issue 41).

The wheel is built from this checkout (no network: ``--no-build-isolation``). The fresh environment is a new venv
whose site-packages holds the wheel's files and links to this environment's other packages, so that tinav sits in
``site-packages`` beside transformers, as after ``pip install tinav``. Every command runs from a folder outside the
checkout, with no ``PYTHONPATH``.
"""

import json
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(tmp / "dist"), str(ROOT)], check=True, capture_output=True
    )
    (wheel,) = (tmp / "dist").glob("tinav-*.whl")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(tmp / "venv")], check=True)
    python = tmp / "venv" / "bin" / "python"
    site = Path(
        subprocess.run(
            [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], capture_output=True, text=True
        ).stdout.strip()
    )
    for dep in Path(sysconfig.get_paths()["purelib"]).iterdir():
        if not dep.name.startswith(("tinav", "__editable__", "__pycache__", "pip")):
            (site / dep.name).symlink_to(dep)
    subprocess.run([*pip, "--python", str(python), "install", "--no-deps", "--no-index", str(wheel)], check=True, capture_output=True)
    work = tmp / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"TINAV_THREADS": "1", "OMP_NUM_THREADS": "1"}

    def run(*argv):
        r = subprocess.run([str(python), *argv], cwd=work, env=env, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, (argv, r.stderr[-3000:])
        return r

    return run, site, work


def test_the_installed_package_is_the_wheel_in_site_packages(installed):
    run, site, _ = installed
    where = run(
        "-c", "import tinav, tinav.kernels, tinav.envs; print(tinav.__file__, tinav.kernels.__file__, tinav.envs.__file__)"
    ).stdout.split()
    assert all(Path(w).is_relative_to(site / "tinav") for w in where), where
    assert run("-m", "tinav.agent.zoo", "list").stdout.count("-r2r") >= 2
    script = site.parents[2] / "bin" / "tinav"  # the console script, with its subcommands
    r = subprocess.run([str(script), "eval", "--help"], cwd=site.parents[3], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("usage: tinav eval"), r.stdout[:300] + r.stderr[-2000:]


@pytest.mark.parametrize("agent", ["graph-cma-r2r", "bg-cma-r2r"])
def test_a_shipped_agent_evaluates_from_the_installed_wheel(installed, tiny_dataset, agent):
    # It failed with "No module named 'transformers'": the text encoder took site-packages off sys.path.
    run, _, work = installed
    run("-m", "tinav.eval", "--agent", agent, "--data", str(tiny_dataset), "--episodes", "3", "--out", f"{agent}.json")
    assert len(json.loads((work / f"{agent}.json").read_text())["episodes"]) == 3


def test_a_demo_video_and_a_training_epoch_from_the_installed_wheel(installed, tiny_dataset, predictor, rgb):
    run, _, work = installed
    run(
        "-m",
        "tinav.demo",
        "--data",
        str(tiny_dataset),
        "--agent",
        "bg-cma-r2r",
        "--out",
        "d.mp4",
        "--size",
        "256x144",
        "--max-frames",
        "20",
    )
    assert (work / "d.mp4").stat().st_size > 1000
    run("-m", "tinav.train", "--model", "bg-cma", "--data", str(tiny_dataset), "--out", "run", "--preset", "quick", "--epochs", "1",
        "--predictor", str(predictor), "--rgb-encoder", str(rgb), "--threads", "1")  # fmt: skip
    assert [json.loads(x)["epoch"] for x in (work / "run" / "log.jsonl").read_text().splitlines()] == [1]


def test_pyproject_lists_every_package_of_the_tree():
    """A package folder missing from ``packages`` is missing from the wheel (``tinav.training`` once was); said in seconds."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = set()
    for top, name in ((ROOT / "tinav", "tinav"), (ROOT / "kernels", "tinav.kernels"), (ROOT / "envs", "tinav.envs")):
        for init in top.rglob("__init__.py"):  # a checkout's tinav/envs link to envs/ names the same packages
            found.add(".".join([name, *init.parent.relative_to(top).parts]))
    assert found - listed == set(), "add to pyproject's packages"
    assert "tinav.training" in found
