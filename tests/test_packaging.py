"""A non-editable install carries the pipeline, its configs and the demo's SAVi: built as a wheel, installed into a
folder of its own, and used from another folder, where the repository's files are out of reach."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).parents[1]
# Parsed exactly as lerobot-train parses its command line (lerobot's own parser.wrap), from a folder that is not the
# repository: the configs and the pipeline must come from the installed package.
CHECK = """
import sys
from pathlib import Path

from lerobot.configs import parser
from lerobot.configs.train import TrainPipelineConfig
from lerobot.utils.import_utils import register_third_party_plugins

from lerobot_slotwm.pipeline import commands

register_third_party_plugins()  # as lerobot-train does: finds the installed lerobot_policy_slotwm distribution
installed = Path(sys.argv[1]).resolve()
assert commands.CPU_CONFIGS.resolve().is_relative_to(installed), commands.CPU_CONFIGS
# the SAVi that the demo starts from travels too
assert commands.PACKAGED_SAVI.resolve().is_relative_to(installed), commands.PACKAGED_SAVI
assert (commands.PACKAGED_SAVI / "model.safetensors").is_file() and (commands.PACKAGED_SAVI / "config.json").is_file()
paths = sorted(commands.CONFIGS.glob("*/*.json"))
print("configs:", " ".join(f"{path.parent.name}/{path.name}" for path in paths))


@parser.wrap()
def parse(config: TrainPipelineConfig):
    return config


for path in paths:
    sys.argv = ["lerobot-train", f"--config_path={path}"]
    config = parse()
    assert config.policy.type == "slotwm", path
print("steps of configs/cpu/savi.json:", commands.config_value("savi", "steps"))
"""


def test_a_wheel_installed_elsewhere_has_the_pipeline_and_configs_that_lerobot_train_parses(tmp_path):
    source = tmp_path / "source"
    shutil.copytree(
        REPO, source, symlinks=True,
        ignore=shutil.ignore_patterns(".git", ".venv", "outputs", "build", "*.egg-info", "__pycache__", "tests"),
    )  # fmt: skip
    wheels, target = tmp_path / "wheels", tmp_path / "installed"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(source)], check=True)
    (wheel,) = wheels.glob("lerobot_policy_slotwm-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(target), str(wheel)], check=True)
    shutil.rmtree(source)  # nothing may still point into the source tree

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target), "HF_HUB_OFFLINE": "1"}
    result = subprocess.run(
        [sys.executable, "-c", CHECK, str(target)], cwd=elsewhere, env=env, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    shipped = sorted(f"{path.parent.name}/{path.name}" for path in (REPO / "configs").glob("*/*.json"))
    assert f"configs: {' '.join(shipped)}" in result.stdout
    demo = subprocess.run(
        [sys.executable, "-m", "lerobot_slotwm.pipeline.demo", "--help"], cwd=elsewhere, env=env, capture_output=True,
        text=True,
    )  # fmt: skip
    assert demo.returncode == 0 and "--savi-steps" in demo.stdout, demo.stderr[-3000:]
