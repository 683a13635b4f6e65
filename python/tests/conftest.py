"""Fixtures shared by the package's tests: the `evovis` command (to compare with), a small
generated scene written as a dataset folder, and one detector the CLI evolved on it.

The CLI is found through EVOVIS_BIN (python/test sets it) or at target/release/evovis; without
it these tests fail, saying so, rather than skip: they compare Python with the CLI."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Settings small enough for seconds of evolution, used by the CLI and Python alike.
QUICK = dict(generations=120, islands=2, nodes=30, seed=4)


def cli_flags(settings):
    flags = []
    for key, value in settings.items():
        flags += ["--" + key.replace("_", "-").rstrip("-"), str(value)]
    return flags


@pytest.fixture(scope="session")
def evovis_bin():
    path = Path(os.environ.get("EVOVIS_BIN", ROOT / "target" / "release" / "evovis"))
    if not path.is_file():
        pytest.fail(
            f"{path}: no evovis binary to compare with (cargo build --release -p cli, or set EVOVIS_BIN)"
        )
    return path


@pytest.fixture(scope="session")
def run_cli(evovis_bin):
    def run(*args, check=True):
        done = subprocess.run(
            [str(evovis_bin), *map(str, args)], capture_output=True, text=True, cwd=ROOT
        )
        if check and done.returncode != 0:
            raise AssertionError(f"evovis {' '.join(map(str, args))} failed:\n{done.stderr}")
        return done

    return run


@pytest.fixture(scope="session")
def scene(tmp_path_factory, run_cli):
    """A generated tabletop scene (a red mug among distractors), 96x72, as `evovis generate`
    writes it."""
    folder = tmp_path_factory.mktemp("data") / "scene"
    run_cli("generate", folder, "--seed", 3, "--width", 96, "--height", 72)
    return folder


@pytest.fixture(scope="session")
def cli_detector(tmp_path_factory, run_cli, scene):
    """The detector.json `evovis evolve` writes on the scene with QUICK settings."""
    out = tmp_path_factory.mktemp("cli_evolve")
    run_cli("evolve", scene, "--out", out, *cli_flags(QUICK))
    return out / "detector.json"
